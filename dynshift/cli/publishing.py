"""`dynshift publish`: a dataset as a bundle with its card and checksums, and checking one."""

from __future__ import annotations

import os
from pathlib import Path

import click

from dynshift.core.errors import DynshiftError


@click.command()
@click.argument("dataset_id", required=False)
@click.option("--out", type=click.Path(path_type=Path), help="The bundle folder to write.")
@click.option("--license", "license_", default="cc-by-4.0", show_default=True,
              help="The license the dataset card declares (an SPDX id).")  # fmt: skip
@click.option("--verify", "verify_dir", type=click.Path(path_type=Path),
              help="Instead, check a bundle's files against its SHA256SUMS.")  # fmt: skip
@click.option("--to", "remote", help="Then upload it with Minari to hf://ORG (token: $HF_TOKEN).")
@click.option("--force", is_flag=True, help="Replace a bundle dynshift wrote at --out.")
def publish(
    dataset_id: str | None,
    out: Path | None,
    license_: str,
    verify_dir: Path | None,
    remote: str | None,
    force: bool,
) -> None:
    """Write DATASET_ID as a bundle: Minari layout, dataset card, SHA-256 checksums, weights."""
    from dynshift.publishing import PublishConfig, check_remote, describe, publish, upload, verify

    if verify_dir is not None:
        if dataset_id or out:
            raise DynshiftError("--verify DIR checks a bundle; give it alone")
        verdict = verify(verify_dir)
        if not verdict.ok:
            raise DynshiftError(describe(verdict, verify_dir))
        click.echo(describe(verdict, verify_dir))
        return
    if not dataset_id or out is None:
        raise DynshiftError("give DATASET_ID and --out DIR (or --verify DIR)")
    token = ""
    if remote is not None:
        check_remote(remote)
        token = os.environ.get("HF_TOKEN", "")
        if not token:
            raise DynshiftError("--to needs a Hugging Face token in $HF_TOKEN")
    publish(PublishConfig(dataset_id, license_), out, force=force)
    click.echo(f"wrote {out}: README.md (dataset card), SHA256SUMS, datasets/{dataset_id}")
    if remote is not None:
        for uploaded in upload(out, remote, token):
            click.echo(f"uploaded {uploaded} to {remote}")
