"""``verify --wind 0,3,6,9``: a disturbance option given a comma-separated list is a sweep.

Only ``verify`` reads a list: it takes the swept option out of the command line here, before
plan-and-fly's own parser sees it, and flies one campaign per value with that value put back
(mission.cli.verify). Everywhere else a list is refused by the option's type (mission.cli.disturb).
One option is swept at a time, so that each point of the curve differs from the next in one thing.
"""
from __future__ import annotations

from dataclasses import dataclass

from sitl.disturbance import GPS_MODELS

from .common import UsageError

# option -> (argparse dest, unit, numeric); numeric values are flown and drawn in ascending order,
# GPS models in the order given.
SWEEPABLE = {"--wind": ("wind", "m/s", True), "--wind-dir": ("wind_dir", "deg", True),
             "--turbulence": ("turbulence", "m/s", True), "--gps": ("gps", None, False)}


@dataclass
class Sweep:
    option: str  # "--wind"
    values: list  # floats (ascending) or GPS model names (as given)
    rest: list[str]  # the command line without the swept option

    @property
    def dest(self) -> str:
        return SWEEPABLE[self.option][0]

    @property
    def unit(self) -> str | None:
        return SWEEPABLE[self.option][1]

    @property
    def numeric(self) -> bool:
        return SWEEPABLE[self.option][2]

    def text(self, value) -> str:
        """A value as a command line and a directory name say it: 3.0 -> '3'."""
        return f"{value:g}" if self.numeric else str(value)

    def argv(self, value) -> list[str]:
        """The command line of the campaign at one value."""
        return [*self.rest, self.option, self.text(value)]

    def dirname(self, value) -> str:
        return f"{self.option.lstrip('-')}-{self.text(value)}"


def _occurrences(rest: list[str]) -> list[tuple[int, int, str, str]]:
    """(start, token count, option, value text) of every sweepable option, as ``--wind 3`` or ``--wind=3``."""
    found = []
    for i, tok in enumerate(rest):
        if tok in SWEEPABLE and i + 1 < len(rest):
            found.append((i, 2, tok, rest[i + 1]))
        elif "=" in tok and tok.split("=", 1)[0] in SWEEPABLE:
            opt, text = tok.split("=", 1)
            found.append((i, 1, opt, text))
    return found


def parse_values(option: str, text: str) -> list:
    """The values of ``--option A,B,...``; a bad list is refused in one line naming the option."""
    numeric = SWEEPABLE[option][2]
    values = []
    for k, item in enumerate(text.split(","), start=1):
        item = item.strip()
        if not item:
            raise UsageError(f"{option} {text}: item {k} of the list is empty")
        if numeric:
            try:
                value = float(item)
            except ValueError:
                raise UsageError(f"{option} {text}: item {k} of the list, {item!r}, is not a number") from None
        elif item not in GPS_MODELS:
            raise UsageError(f"{option} {text}: item {k} of the list, {item!r}, is not one of {', '.join(GPS_MODELS)}")
        else:
            value = item
        if value in values:
            raise UsageError(f"{option} {text}: {item} is in the list twice")
        values.append(value)
    return sorted(values) if numeric else values


def split_sweep(rest: list[str]) -> Sweep | None:
    """The sweep in verify's other options, if one is given a list; None if none is."""
    found = _occurrences(rest)
    lists = [(i, n, opt, text) for i, n, opt, text in found if "," in text]
    if not lists:
        return None
    options = sorted({opt for _, _, opt, _ in lists})
    if len(options) > 1:
        raise UsageError(f"{' and '.join(options)} are both given a list: a sweep varies one option at a time")
    option = options[0]
    if sum(1 for _, _, opt, _ in found if opt == option) > 1:
        raise UsageError(f"{option} is given more than once, with a list: give the values as one list")
    i, n, _, text = lists[0]
    return Sweep(option, parse_values(option, text), rest[:i] + rest[i + n:])
