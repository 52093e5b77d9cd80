"""No file of the repository refers to a file outside it (a design note or a shared folder
that only its authors had), and every relative Markdown link points at a file that exists
inside the repository."""
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TEXT = (".py", ".md", ".toml", ".sh", ".txt", ".in", ".cpp", ".h", ".json", ".cfg", ".yml", ".yaml")
#: what a reference to the outside looked like (spelt in pieces so this file does not match)
OUTSIDE = [re.compile(p) for p in (r"\.\./" + "shared", r"(?<![\w/])" + "shared/", "DESIGN" + r"\.md")]


def tracked_text_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / f for f in out.splitlines() if f.endswith(TEXT) or "/" not in f and f in ("ci/run",)]


def test_no_file_refers_to_files_outside_the_repository():
    hits = []
    for p in tracked_text_files():
        if p == Path(__file__).resolve() or not p.is_file():
            continue
        for n, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if any(rx.search(line) for rx in OUTSIDE):
                hits.append(f"{p.relative_to(ROOT)}:{n}: {line.strip()[:120]}")
    assert not hits, "references outside the repository:\n" + "\n".join(hits)


def test_relative_markdown_links_resolve_inside_the_repository():
    bad = []
    for p in tracked_text_files():
        if p.suffix != ".md" or not p.is_file():
            continue
        for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            for target in re.findall(r"\]\(([^)\s]+)\)", line):
                if re.match(r"[a-z]+:", target) or target.startswith("#"):
                    continue  # a URL or an anchor
                path = (p.parent / target.split("#")[0]).resolve()
                if ROOT not in (path, *path.parents) or not path.exists():
                    bad.append(f"{p.relative_to(ROOT)}:{n}: {target}")
    assert not bad, "broken or outside links:\n" + "\n".join(bad)
