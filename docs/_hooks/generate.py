"""mkdocs hook: the pages generated from code (CLI reference, shift catalogue) at build time."""

from __future__ import annotations

from typing import Any

from mkdocs.structure.files import File, Files


def on_files(files: Files, config: Any) -> Files:
    from dynshift.cli import quiet_settotalmass_warning
    from dynshift.cli.reference import markdown as cli_markdown
    from dynshift.envs.catalogue import catalogue
    from dynshift.envs.catalogue import markdown as shifts_markdown

    quiet_settotalmass_warning()  # the catalogue compiles the stock HalfCheetah, as the CLI does
    pages = {"cli.md": cli_markdown(), "shifts.md": shifts_markdown(catalogue()) + "\n"}
    for uri, text in pages.items():
        stale = files.get_file_from_path(uri)
        if stale is not None:
            files.remove(stale)
        files.append(File.generated(config, uri, content=text))
    return files
