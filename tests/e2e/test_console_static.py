"""The console's static files, without a browser: offline-only, complete, consistent."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

from backend.viz.hexapod_geometry import TERRAIN_COLORS

CONSOLE = Path(__file__).resolve().parents[2] / "console"


def test_nothing_points_outside_the_backend() -> None:
    for path in CONSOLE.rglob("*"):
        if path.suffix not in (".html", ".css", ".js"):
            continue
        text = path.read_text()
        # No absolute URLs, no protocol-relative ones, no @import of remote CSS.
        assert not re.search(r"https?://", text), path
        assert not re.search(r"""(src|href)\s*=\s*["']//""", text), path
        assert "@import" not in text, path


def test_the_console_asks_for_system_fonts_only() -> None:
    # Offline, and nothing for a browser (or a screenshot) to wait for: no web fonts.
    for path in CONSOLE.rglob("*"):
        if path.suffix in (".html", ".css", ".js"):
            text = path.read_text()
            assert "@font-face" not in text and "FontFace" not in text, path
            assert not re.search(r"\.(woff2?|ttf|otf)\b", text), path


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        for key in ("src", "href"):
            if a.get(key) and tag in ("script", "link"):
                self.refs.append(a[key] or "")
        if a.get("id"):
            self.ids.add(a["id"] or "")


def test_page_references_exist_and_every_id_the_script_uses_is_in_the_page() -> None:
    parser = _Refs()
    parser.feed((CONSOLE / "index.html").read_text())
    local = [r for r in parser.refs if not r.startswith("data:")]
    assert local and all((CONSOLE / r).is_file() for r in local), local
    script = (CONSOLE / "console.js").read_text()
    used = set(re.findall(r"""\$\("([a-z0-9-]+)"\)""", script))
    assert used and used <= parser.ids, sorted(used - parser.ids)


def test_terrain_palette_matches_the_3d_view() -> None:
    script = (CONSOLE / "console.js").read_text()
    js = dict(re.findall(r"(\w+): \"rgb\((\d+,\d+,\d+)\)\"", script))
    py = {k: ",".join(str(c) for c in v) for k, v in TERRAIN_COLORS.items()}
    assert js == py
