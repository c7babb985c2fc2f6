"""mkdocs hook: pages that live elsewhere in the repository, served from there at build time (no copies in git).

- `results/`: every file of eval/results (the benchmark pages, their plots), an index of them, and the nav;
- `model-card.md`: slam_prior/assets/models/tiny_synth.md;
- `<!-- readme: NAME -->` in a page: the README's block between `<!-- NAME -->` and `<!-- /NAME -->`, its
  links made relative to the page (eval/results/X -> results/X, docs/images/X -> images/X).
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "eval" / "results"
MODEL_CARD = ROOT / "slam_prior" / "assets" / "models" / "tiny_synth.md"
README = ROOT / "README.md"
INCLUDE = re.compile(r"<!-- readme: ([\w-]+) -->")
LINK_PREFIXES = {"eval/results/": "results/", "docs/images/": "images/"}


def results_pages() -> list[Path]:
    return sorted(RESULTS.glob("*.md"))


def page_title(path: Path) -> str:
    """The first `# ` heading of a Markdown file, else its name."""
    for line in path.read_text().splitlines():
        if line.startswith("# "):
            return line[2:].strip()
    return path.stem


def results_index() -> str:
    lines = ["# Results", "",
             "Each page is a file of `eval/results/`, written by the benchmark it names with the command line and "
             "the machine (CPU model and vector instructions) it ran on. Speeds hold for that CPU only.", "",
             "| page | file |", "| --- | --- |"]
    lines += [f"| [{page_title(p)}]({p.name}) | `eval/results/{p.name}` |" for p in results_pages()]
    return "\n".join(lines) + "\n"


def readme_block(name: str) -> str:
    """The README's text between `<!-- name -->` and `<!-- /name -->`."""
    match = re.search(rf"<!-- {name} -->\n(.*?)<!-- /{name} -->", README.read_text(), re.S)
    if match is None:
        raise KeyError(f"README.md has no block <!-- {name} --> … <!-- /{name} -->")
    return match.group(1)


def relink(markdown: str, page_uri: str) -> str:
    """README-relative link targets rewritten for a page at `page_uri` of the site."""
    base = posixpath.dirname(page_uri)

    def target(match: re.Match) -> str:
        url = match.group(1)
        for prefix, site in LINK_PREFIXES.items():
            if url.startswith(prefix):
                url = posixpath.relpath(site + url[len(prefix):], base or ".")
        return f"]({url})"

    return re.sub(r"\]\(([^)\s]+)\)", target, markdown)


def on_config(config):
    """The nav's `Results` entry expanded to the index and one entry per results page."""
    for i, item in enumerate(config.nav or []):
        if isinstance(item, dict) and "Results" in item:
            pages = [{"Overview": "results/index.md"}]
            pages += [{page_title(p): f"results/{p.name}"} for p in results_pages()]
            config.nav[i] = {"Results": pages}
    return config


def on_files(files, config):
    from mkdocs.structure.files import File

    files.append(File.generated(config, "results/index.md", content=results_index()))
    for path in sorted(RESULTS.iterdir()):
        if path.is_file():
            files.append(File.generated(config, f"results/{path.name}", abs_src_path=str(path)))
    files.append(File.generated(config, "model-card.md", abs_src_path=str(MODEL_CARD)))
    return files


def on_page_markdown(markdown, page, config, files):
    return INCLUDE.sub(lambda m: relink(readme_block(m.group(1)), page.file.src_uri), markdown)
