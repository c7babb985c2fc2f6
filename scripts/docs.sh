#!/usr/bin/env bash
# Set up if needed, then build the documentation site (mkdocs-material, strict: a broken link or a missing page
# fails) into site/ and serve it with live reload on http://127.0.0.1:8000. Extra arguments go to `mkdocs serve`
# (e.g. -a 0.0.0.0:8000). The command-line page and the result pages are generated at build time.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export NO_MKDOCS_2_WARNING=1
.venv/bin/mkdocs build --strict
exec .venv/bin/mkdocs serve "$@"
