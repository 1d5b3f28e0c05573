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
