"""The documentation: the site builds with `mkdocs build --strict` (a broken link or a missing page fails it), the
command-line page covers every option, and the README's benchmark numbers are those of the result pages they
link (the demo's table is the one eval/results/demo.md recorded)."""

import importlib.util
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
NUMBER = re.compile(r"(?<![\w.])\d{1,3}(?:,\d{3})+(?:\.\d+)?|(?<![\w.])\d+(?:\.\d+)?")
LINK = re.compile(r"\]\((eval/results/[^)\s]+\.md)\)")


def readme_block(name: str, text: str | None = None) -> str:
    text = README.read_text() if text is None else text
    match = re.search(rf"<!-- {name} -->\n(.*?)<!-- /{name} -->", text, re.S)
    assert match, f"README.md has no block <!-- {name} -->"
    return match.group(1)


def numbers(text: str) -> list[str]:
    return [n.replace(",", "") for n in NUMBER.findall(text)]


def decimals(number: str) -> int:
    return len(number.split(".")[1]) if "." in number else 0


def found_in(number: str, source_numbers: list[str]) -> bool:
    """Whether `number` is one of `source_numbers` as written, or rounded to its own decimals."""
    digits, value = decimals(number), float(number)
    return any(decimals(s) >= digits and round(float(s), digits) == value for s in source_numbers)


def unmatched_numbers(table: str, root: Path = ROOT) -> list[str]:
    """Numbers of each table row (its cells before the source links) that none of its linked files holds."""
    missing = []
    for row in table.splitlines():
        links = LINK.findall(row)
        if not links:
            continue
        cells = row.strip().strip("|").split("|")
        claimed = numbers("|".join(c for c in cells if not LINK.search(c)))
        source = numbers("\n".join((root / link).read_text() for link in links))
        missing += [f"{n} ({row.split('|')[1].strip()})" for n in claimed if not found_in(n, source)]
    return missing


def test_readme_is_short():
    assert len(README.read_text().splitlines()) <= 150


def test_readme_expectations_are_the_numbers_of_their_result_pages():
    table = readme_block("expectations")
    assert len([row for row in table.splitlines() if LINK.search(row)]) >= 8
    assert unmatched_numbers(table) == []


def test_a_changed_number_is_caught():
    table = readme_block("expectations")
    changed = table.replace("t_rel 5.14 %", "t_rel 5.16 %")
    assert changed != table
    assert unmatched_numbers(changed) == ["5.16 (held-out synthetic drive, 483 m)"]
    assert found_in("0.094", ["0.0937"]) and not found_in("0.0937", ["0.094"])


def test_readme_demo_table_is_the_recorded_one():
    block = readme_block("demo-table").strip()
    assert block.startswith("```") and block.endswith("```")
    table = block.strip("`").strip("\n")
    recorded = (ROOT / "eval" / "results" / "demo.md").read_text()
    assert f"```\n{table}\n```" in recorded
    assert "Machine:" in recorded


def shell_commands(markdown: str) -> list[str]:
    """The `slam-prior ...` lines of the fenced code blocks (continuation lines joined)."""
    commands = []
    for block in re.findall(r"```[a-z]*\n(.*?)```", markdown, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            if line.strip().startswith("slam-prior "):
                commands.append(line.strip())
    return commands


@pytest.mark.parametrize("page", ["README.md", "docs/tasks.md", "docs/getting-started.md"])
def test_the_commands_shown_parse(page):
    from slam_prior.cli import build_parser

    commands = shell_commands((ROOT / page).read_text())
    assert commands or page != "README.md"
    for command in commands:
        try:
            build_parser().parse_args(shlex.split(command, comments=True)[1:])
        except SystemExit:
            pytest.fail(f"{page}: {command!r} does not parse")


def load_hook(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "docs" / "hooks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_command_line_page_has_every_command_and_option():
    from slam_prior.cli import build_parser

    hook = load_hook("cli_reference")
    parser = build_parser()
    page = hook.cli_markdown(parser)
    for name, sub in hook.subcommands(parser).items():
        assert f"## `slam-prior {name}`" in page
        for action in sub._actions:
            for option in action.option_strings:
                assert f"`{option}" in page or f", {option}" in page, (name, option)


def test_readme_blocks_are_relinked_for_the_site():
    hook = load_hook("repo_pages")
    text = "[a](eval/results/slam.md) ![b](docs/images/x.png) [c](https://example.org)"
    assert hook.relink(text, "index.md") == "[a](results/slam.md) ![b](images/x.png) [c](https://example.org)"
    assert hook.relink(text, "guide/page.md").startswith("[a](../results/slam.md)")


def mkdocs_build(config: Path, site: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(config),
                           "--site-dir", str(site)], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_the_site_builds_strictly(tmp_path):
    pytest.importorskip("mkdocs")
    built = mkdocs_build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert built.returncode == 0, built.stdout + built.stderr
    site = tmp_path / "site"
    assert "--prior-frames" in (site / "cli" / "index.html").read_text()
    assert "open_dataset" in (site / "api" / "index.html").read_text()
    assert "Model card" in (site / "model-card" / "index.html").read_text()
    for page in (ROOT / "eval" / "results").glob("*.md"):
        assert (site / "results" / page.stem / "index.html").is_file(), page.name
    home = (site / "index.html").read_text()
    assert "results/slam_real/" in home and "<!-- readme:" not in home


def test_a_broken_link_fails_the_build(tmp_path):
    pytest.importorskip("mkdocs")
    settings = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "index.md").write_text("# Home\n\nSee [the missing page](missing.md).\n")
    config = tmp_path / "mkdocs.yml"
    config.write_text(yaml.safe_dump({"site_name": "check", "docs_dir": str(docs), "strict": True,
                                      "validation": settings["validation"], "nav": [{"Home": "index.md"}]}))
    built = mkdocs_build(config, tmp_path / "site")
    assert built.returncode != 0
    assert "missing.md" in built.stdout + built.stderr
