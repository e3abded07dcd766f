"""The console's static files, without a browser: offline-only, complete, consistent."""

from __future__ import annotations

import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

from backend.viz.hexapod_geometry import TERRAIN_COLORS

CONSOLE = Path(__file__).resolve().parents[2] / "console"
MODULES = sorted((CONSOLE / "js").rglob("*.js"))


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
    script = "\n".join(p.read_text() for p in MODULES)
    # $("id"), input("id"), button("id"), ...: the util.js lookups by id.
    used = set(re.findall(
        r"""\b(?:\$|input|select|button|canvas|iframe|dialog)\("([a-z0-9-]+)"\)""", script))
    assert used and used <= parser.ids, sorted(used - parser.ids)


def test_every_module_is_type_checked_and_imports_only_local_files() -> None:
    assert MODULES, "console/js has no modules"
    for path in MODULES:
        text = path.read_text()
        assert text.startswith("// @ts-check"), path
        for spec in re.findall(r"""^import .* from "([^"]+)";$""", text, flags=re.M):
            assert spec.startswith("."), (path, spec)
            assert (path.parent / spec).resolve().is_file(), (path, spec)
    html = (CONSOLE / "index.html").read_text()
    assert '<script type="module" src="js/main.js"></script>' in html


def test_the_wire_types_are_generated_from_the_schemas() -> None:
    # console/js/wire.d.ts is what tsc checks the console against: regenerate it after a
    # change to backend/core/schemas.py (python console/tools/gen_types.py).
    done = subprocess.run([sys.executable, str(CONSOLE / "tools" / "gen_types.py"), "--check"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def test_terrain_palette_matches_the_3d_view() -> None:
    script = (CONSOLE / "js" / "terrains.js").read_text()
    js = dict(re.findall(r"(\w+): \"rgb\((\d+,\d+,\d+)\)\"", script))
    py = {k: ",".join(str(c) for c in v) for k, v in TERRAIN_COLORS.items()}
    assert js == py
