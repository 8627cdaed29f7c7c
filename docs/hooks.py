"""MkDocs hook: the benchmark records (benchmarks/**/*.md and their pictures) become pages of the site.

The pages in docs/ link the records and show their pictures by their place in the repository
(``../benchmarks/RESULTS.md``, ``../benchmarks/reproduction/letters_grid.png``), so the same links work
on GitHub. MkDocs serves only files inside ``docs_dir``: this hook adds every record and picture
under ``benchmarks/`` to the site as ``benchmarks/...`` (no copy in docs/) and points those links
there. Loaded by ``hooks:`` in mkdocs.yml; the page itself is excluded from the site there.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File

RECORDS = "benchmarks"
SUFFIXES = (".md", ".png")
_LINK = re.compile(r"(\]\()([^)\s]+)(\))")


def _root(config) -> Path:
    return Path(config.config_file_path).resolve().parent


def on_files(files, config):
    root = _root(config)
    for path in sorted((root / RECORDS).rglob("*")):
        if path.suffix in SUFFIXES and path.is_file():
            uri = path.relative_to(root).as_posix()
            files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files


def on_page_markdown(markdown, page, config, files):
    """A link from a page in docs/ to ``benchmarks/...`` in the repository goes to the record's copy
    in the site, ``docs/benchmarks/...``; links inside the records are relative already."""
    if page.file.src_uri.startswith(RECORDS + "/"):
        return markdown
    page_dir = posixpath.dirname(page.file.src_uri)
    depth_to_root = posixpath.relpath(".", page_dir) if page_dir else "."

    def fix(m: re.Match) -> str:
        target = m.group(2)
        if "://" in target or target.startswith(("#", "/")):
            return m.group(0)
        in_repo = posixpath.normpath(posixpath.join("docs", page_dir, target))
        if not in_repo.startswith(RECORDS + "/"):
            return m.group(0)
        return m.group(1) + posixpath.normpath(posixpath.join(depth_to_root, in_repo)) + m.group(3)

    return _LINK.sub(fix, markdown)
