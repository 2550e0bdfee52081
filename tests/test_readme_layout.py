"""The README's layout section is the tree's: every package and module, with what it is for.

The section between the README's ``layout:begin`` and ``layout:end`` markers is made from
the source: the layers of tests/test_layers.py, and the first line of each package's and
module's docstring. A module added, moved or renamed without the README following fails
here; ``python tests/test_readme_layout.py --write`` rewrites the section from the tree.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_layers import LAYERS, SRC  # noqa: E402  (the one list of layers)

README = ROOT / "README.md"
# A sentence ends at ". " before a capital, but not in "eq. 1", "Fig. 4" or "START ... END".
SENTENCE_END = re.compile(r"(?<!\beq)(?<!\bFig)(?<!\.\.)\.\s+(?=[A-Z`])")
BEGIN = "<!-- layout:begin: made by `python tests/test_readme_layout.py --write` -->"
END = "<!-- layout:end -->"


def summary(path: Path) -> str:
    """The first sentence of a module's docstring (its job), without a final period."""
    doc = (ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or "").strip()
    assert doc, f"{path.relative_to(ROOT)}: no docstring saying what the module is for"
    paragraph = " ".join(line.strip() for line in doc.split("\n\n")[0].splitlines())
    return SENTENCE_END.split(paragraph)[0].rstrip(".:")


def package_lines(folder: Path, depth: int) -> list[str]:
    """Bullets for a package's modules and sub-packages, sub-packages after modules."""
    lines = []
    indent = "  " * depth
    modules = sorted(p for p in folder.glob("*.py") if p.name != "__init__.py")
    for path in modules:
        lines.append(f"{indent}- `{path.relative_to(SRC).as_posix()}`: {summary(path)}")
    for sub in sorted(p for p in folder.iterdir() if (p / "__init__.py").is_file()):
        lines.append(
            f"{indent}- `{sub.relative_to(SRC).as_posix()}/`: {summary(sub / '__init__.py')}"
        )
        lines += package_lines(sub, depth + 1)
    return lines


def layout_section() -> str:
    lines = [
        BEGIN,
        "",
        "| layer | package | what it is for |",
        "|---|---|---|",
    ]
    for layer, names in LAYERS:
        for name in names:
            folder, module = SRC / name, SRC / f"{name}.py"
            if folder.is_dir():
                lines.append(f"| {layer} | `{name}/` | {summary(folder / '__init__.py')} |")
            else:
                lines.append(f"| {layer} | `{name}.py` | {summary(module)} |")
    lines += ["", "<details><summary>What each module is for</summary>", ""]
    for _layer, names in LAYERS:
        for name in names:
            folder = SRC / name
            if folder.is_dir():
                lines.append(f"- `{name}/`")
                lines += package_lines(folder, 1)
    lines += ["", "</details>", "", END]
    return "\n".join(lines)


def readme_section(text: str) -> str:
    assert BEGIN in text and END in text, f"README.md has no {BEGIN!r} … {END!r} section"
    start = text.index(BEGIN)
    return text[start : text.index(END, start) + len(END)]


def test_the_readme_layout_is_the_tree():
    text = README.read_text(encoding="utf-8")
    assert readme_section(text) == layout_section(), (
        "README.md's layout section is not the tree's: run "
        "`python tests/test_readme_layout.py --write`"
    )


def test_the_layers_are_numbered_without_gaps():
    numbers = [layer for layer, _names in LAYERS]
    assert numbers == list(range(len(numbers))), numbers


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_readme_layout.py --write")
    text = README.read_text(encoding="utf-8")
    README.write_text(text.replace(readme_section(text), layout_section()), encoding="utf-8")
    print(f"{README}: layout section rewritten from {SRC}")
