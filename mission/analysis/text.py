"""The reports' small text pieces, shared by report.md, the log sections and campaign.md."""
from __future__ import annotations


def metres(v, digits: int = 2) -> str:
    """A number to ``digits`` decimals, or n/a."""
    return "n/a" if v is None else f"{v:.{digits}f}"


def table(header: list[str], rows: list[list]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def link_line(d: dict) -> str:
    """run.json's ``link_health`` in one line (the console, report.md, the live view)."""
    pct = lambda v: "n/a" if v is None else f"{v:.0%}"  # noqa: E731
    rtt = d.get("rtt_median_s")
    radio = d.get("radio_status")
    return (f"link: downlink loss {pct(d.get('downlink_loss'))} ({d.get('frames_lost', 0)} of {d.get('frames', 0)} frames), "
            f"uplink loss ~{pct(d.get('uplink_loss_estimate'))} (estimated), round trip "
            f"{'n/a' if rtt is None else f'{rtt * 1000:.0f} ms'}, longest silence {d.get('longest_silence_s') or 0:.1f} s"
            + (f", radio rssi {radio.get('rssi')}/{radio.get('remrssi')}" if radio else ""))
