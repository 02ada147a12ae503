"""``hyperlora import-reference``: the reference's released checkpoints -> a model bundle directory.

    hyperlora import-reference --reference /data/style-salad --clip /data/clip-vit-base-patch32 --out /data/bundles/salad
    python jobs/augment.py --config real_augment.yaml --weights /data/bundles/salad

Paths default to the reference repository's layout under ``--reference``; each can be given on its
own. Sizes are the paper's (``ModelConfig.salad``) unless ``--model-config`` names a JSON file of a
``ModelConfig`` (the ``config`` object of a bundle's ``config.json``).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import typer

from . import app


@app.command("import-reference", epilog="Example: hyperlora import-reference --reference ~/style-salad --out out/salad_bundle")
def import_reference(
    out: Path = typer.Option(..., help="bundle directory to write"),
    reference: Path = typer.Option(None, help="root of the reference repository (junhyukjeon/style-salad) "
                                              "with its checkpoints/ folder"),
    vae: Path = typer.Option(None, help="SALAD VAE net_best_fid.tar (default: under --reference)"),
    denoiser: Path = typer.Option(None, help="SALAD denoiser net_best_fid.tar (default: under --reference)"),
    adapter: Path = typer.Option(None, help="HyperLoRA adapter .ckpt (default: checkpoints/t2sm/ours/epoch_0100.ckpt)"),
    mean: Path = typer.Option(None, help="feature mean.npy of the backbone (default: Comp_v6_KLD005/meta)"),
    std: Path = typer.Option(None, help="feature std.npy of the backbone (default: Comp_v6_KLD005/meta)"),
    clip: Path = typer.Option(None, help="local CLIP ViT-B/32 directory (config.json, weights, tokenizer); "
                                         "recorded as an absolute path so every Ray worker finds it"),
    model_config: Path = typer.Option(None, "--model-config", help="JSON ModelConfig for other sizes"),
) -> None:
    """Convert the released SALAD + HyperLoRA checkpoints into a bundle for --weights."""
    from ..errors import InputError
    from ..models.config import ModelConfig
    from ..models.reference_import import ReferenceFiles, bundle_from_reference

    named = {"vae": vae, "denoiser": denoiser, "adapter": adapter, "mean": mean, "std": std}
    try:
        if reference is None:
            unset = [k for k, v in named.items() if v is None]
            if unset:
                raise typer.BadParameter(f"without --reference every file must be given; missing --{unset[0]}",
                                         param_hint="--reference")
            files = ReferenceFiles(**{k: Path(v) for k, v in named.items()})
        else:
            files = ReferenceFiles.under(reference, **named)
        cfg = ModelConfig.from_json(model_config.read_text()) if model_config else ModelConfig.salad()
        if clip is not None:
            cfg = cfg.replace(text_encoder=dataclasses.replace(cfg.text_encoder, kind="clip", path=str(clip.resolve())))
        bundle = bundle_from_reference(files, cfg)
    except (InputError, OSError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(1) from None
    digest = bundle.save(out)
    typer.echo(f"bundle: {out}  content_hash {digest[:8]}  (vae {files.vae.name}, denoiser {files.denoiser.name}, "
               f"adapter {files.adapter.name})")
