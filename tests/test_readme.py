"""The README is a product page that stays true: its links resolve, its commands exist, its examples run.

Also that the docs/ pages link to what exists, and that module docstrings say what a
module is, without dated measurement logs (those live in docs/).
"""

from __future__ import annotations

import ast
import importlib.util
import re
import shlex
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

ROOT = Path(__file__).parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))

#: The docs/ pages the README must link (the rest of what used to be in it lives there).
REQUIRED_DOCS = ("training.md", "results.md", "cpu_training.md", "performance.md", "distributed.md",
                 "design.md", "gpu.md", "CHANGELOG.md")
#: The README's sections, in this order (the anchors' shape: TorchRL, mjlab, MuJoCo Playground).
SECTIONS = ("Install", "Quick start", "Recipes", "A tour of the library", "Package map", "Results",
            "How this differs from the paper", "Development", "Citation")
MAX_README_LINES = 250
DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")


def _text(path: Path = README) -> str:
    return path.read_text(encoding="utf-8")


def _without_code(text: str) -> str:
    return re.sub(r"```.*?```", "", text, flags=re.S)


def _code_blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def _section(text: str, title: str) -> str:
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, flags=re.S | re.M)
    assert match, f"README has no '## {title}' section"
    return match.group(1)


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation but '-' and '_' dropped, spaces as '-'."""
    heading = heading.strip().lower().replace("`", "")
    return re.sub(r"[^\w\- ]", "", heading).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    anchors: set[str] = set()
    for line in _without_code(_text(path)).splitlines():
        if line.startswith("#"):
            slug = _slug(line.lstrip("#"))
            n, unique = 0, slug
            while unique in anchors:  # GitHub numbers repeated headings
                n += 1
                unique = f"{slug}-{n}"
            anchors.add(unique)
    return anchors


def _relative_links(path: Path) -> list[str]:
    links = re.findall(r"\]\(([^)\s]+)\)", _without_code(_text(path)))
    return [link for link in links if not re.match(r"[a-z]+:", link)]


@pytest.mark.parametrize("page", [README, *DOCS], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(page):
    broken = []
    for link in _relative_links(page):
        target, _, anchor = link.partition("#")
        file = (page.parent / target).resolve() if target else page
        if not file.exists():
            broken.append(f"{link} (no such file)")
        elif anchor and file.suffix == ".md" and anchor not in _anchors(file):
            broken.append(f"{link} (no heading '#{anchor}' in {file.relative_to(ROOT)})")
    assert not broken, f"{page.relative_to(ROOT)}: broken links: {broken}"


def test_readme_links_every_doc():
    linked = {(README.parent / link.partition("#")[0]).resolve() for link in _relative_links(README)}
    missing = [name for name in REQUIRED_DOCS if (ROOT / "docs" / name).resolve() not in linked]
    assert not missing, f"README links none of docs/{missing}"


def test_readme_is_a_product_page():
    text = _text()
    lines = text.count("\n")
    assert lines <= MAX_README_LINES, f"README has {lines} lines, allowed {MAX_README_LINES}: details go to docs/"
    headings = re.findall(r"^## (.+)$", _without_code(text), flags=re.M)
    order = [next((i for i, h in enumerate(headings) if h.startswith(s)), None) for s in SECTIONS]
    assert None not in order, f"README lacks sections {[s for s, i in zip(SECTIONS, order) if i is None]}"
    assert order == sorted(order), f"README sections out of order: {headings}"
    assert "**Status" in text.split("\n## ")[0], "README's pitch has no status note"


def test_quick_start_is_the_main_job_and_the_ci_command():
    ci_command = [line for line in _text(ROOT / ".ci" / "run").splitlines() if line.strip()][-1]
    blocks = _code_blocks(_section(_text(), "Quick start"), "bash")
    assert len(blocks) == 1, "the quick start is one block of commands"
    commands = blocks[0].strip().splitlines()
    assert len(commands) == 2, f"the quick start has exactly two commands, got {commands}"
    assert "python recipes/ppo_teacher.py model=moe" in commands[0]
    assert commands[0].startswith("bash scripts/setup.sh && ")
    assert commands[1] == ci_command, f"the quick start's test command differs from .ci/run's {ci_command!r}"


def test_results_are_one_dated_table():
    section = _section(_text(), "Results")
    rows = [line for line in section.splitlines() if line.startswith("|")]
    assert sum(1 for line in section.splitlines() if re.match(r"\|\s*-", line)) == 1, "Results holds one table"
    header, body = rows[0], rows[2:]
    columns = [c.strip() for c in header.strip("|").split("|")]
    assert columns == ["result", "figure", "measured", "details"], columns
    for row in body:
        result, figure, measured, details = (c.strip() for c in row.strip("|").split("|"))
        assert DATE.fullmatch(measured) or figure == "not measured", f"row without its date: {row}"
        assert re.search(r"\]\(docs/", details), f"row without the doc that holds its run: {row}"


def _readme_commands() -> list[list[str]]:
    """Every command of the README's bash blocks and inline code that names a file of this repository."""
    text = _text()
    lines = [line for block in _code_blocks(text, "bash") for line in block.replace("\\\n", " ").splitlines()]
    lines += re.findall(r"`([^`\n]*(?:recipes|scripts|examples)/[^`\n]*|[^`\n]*python -m [^`\n]*)`", _without_code(text))
    commands = []
    for line in lines:
        line = re.sub(r"<[^>]*>", "x", line.split(" #")[0])  # placeholders: <ckpt>, <run>
        for part in re.split(r"&&|;", line):
            if part.strip():
                commands.append(shlex.split(part))
    return commands


def _module_exists(name: str) -> bool:
    """Whether ``python -m name`` finds a module, without importing this package (its import is slow)."""
    if name.split(".")[0] != "parkour_torchrl":
        return importlib.util.find_spec(name) is not None
    base = ROOT.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__main__.py").is_file()


def test_readme_commands_name_existing_files_and_modules():
    missing = []
    for words in _readme_commands():
        for i, word in enumerate(words):
            path = word.split("=")[-1].split(":")[0].strip("[]")
            if re.match(r"(recipes|scripts|examples|tests|conf|pretrained|\.ci)/", path):
                if not (ROOT / path).exists():
                    missing.append(path)
            if word == "-m" and i + 1 < len(words) and words[i + 1] != "slow" and not _module_exists(words[i + 1]):
                missing.append(f"python -m {words[i + 1]}")
    assert not missing, f"the README names what does not exist: {missing}"


def test_readme_recipe_overrides_compose():
    """Every recipe command's overrides are keys and choices its Hydra config has (placeholders aside)."""
    commands = []
    for words in _readme_commands():
        script = next((w for w in words if re.fullmatch(r"recipes/\w+\.py", w)), None)
        if script is None or not (ROOT / "conf" / f"{Path(script).stem}.yaml").exists():
            continue
        # a flag (--video, as recipes/evaluate.py takes it) is its setting set true
        overrides = [w.lstrip("-").replace("-", "_") + "=true" if w.startswith("--") else w
                     for w in words[words.index(script) + 1:] if not w.startswith("hydra.")]
        commands.append((words, Path(script).stem, overrides))
    assert len(commands) >= 5, f"only {len(commands)} recipe commands found in the README"
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        for words, config_name, overrides in commands:
            try:
                compose(config_name=config_name, overrides=overrides)
            except Exception as err:  # noqa: BLE001 - the message names the bad override
                pytest.fail(f"README: {' '.join(words)!r} does not compose: {err}")


def test_readme_python_examples_import():
    for block in _code_blocks(_text(), "python"):
        for line in block.splitlines():
            if re.match(r"(from \S+ )?import ", line):
                exec(line, {})  # noqa: S102 - the README's own import lines


def test_readme_moe_pipeline_example_runs():
    (block,) = [b for b in _code_blocks(_text(), "python") if "MoEPPOLoss(actor, critic)" in b]
    scope: dict = {}
    exec(compile(block, "README.md (MoE pipeline)", "exec"), scope)  # noqa: S102
    out = scope["out"]
    assert {"loss_moe1_aux", "loss_moe2_aux"} <= set(out.keys())


def _module_docstring_log_lines(path: Path) -> list[str]:
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))
    if not doc:
        return []
    prose = re.split(r"^\s*Examples?:\s*$", doc, flags=re.M)[0]  # doctests may name dated folders
    return [line for line in prose.splitlines() if DATE.search(line)]


def test_module_docstrings_hold_no_measurement_logs():
    """A module docstring says what the module is; dated figures belong in docs/ (performance.md, results.md)."""
    dated = {str(p.relative_to(ROOT)): lines for p in sorted((ROOT / "parkour_torchrl").rglob("*.py"))
             if (lines := _module_docstring_log_lines(p))}
    assert not dated, f"module docstrings with dated figures (move them to docs/): {dated}"
