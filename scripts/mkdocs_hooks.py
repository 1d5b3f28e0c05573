"""mkdocs hook (mkdocs.yml `hooks:`): fills docs/cli.md with the command-line reference generated
from the argparse parsers (mission/cli/reference.py) at every build, so that it cannot drift."""
from __future__ import annotations

MARKER = "<!-- cli-reference: generated at build time from the argparse parsers -->"


def on_page_markdown(markdown, page, config, files):
    if page.file.src_uri != "cli.md":
        return markdown
    if MARKER not in markdown:
        raise ValueError(f"docs/cli.md: the marker {MARKER!r} is missing: nowhere to put the generated reference")
    from mission.cli.reference import markdown as reference

    return markdown.replace(MARKER, reference())
