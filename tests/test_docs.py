"""The README's Python blocks run as written, and every relative link in the
README and docs/ points at a file of the repository."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("i", range(len(re.findall(r"```python\n", (ROOT / "README.md").read_text()))))
def test_readme_python_blocks_run(i):
    block = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)[i]
    exec(compile(block, f"README block {i}", "exec"), {})


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_relative_links_resolve(page):
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
        if "://" in target:
            continue
        assert (page.parent / target).exists(), f"{page.name}: {target}"
    # Nothing outside the repository is cited.
    assert "SPEC.md" not in page.read_text() and "../shared" not in page.read_text()


def test_one_version_everywhere():
    import cdpr_env
    from importlib.metadata import version

    cargo = re.search(r'(?m)^version = "([^"]+)"', (ROOT / "Cargo.toml").read_text()).group(1)
    cff = re.search(r"(?m)^version: (\S+)", (ROOT / "CITATION.cff").read_text()).group(1)
    assert cdpr_env.__version__ == cargo == cff == version("cdpr_env")
