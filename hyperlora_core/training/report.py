"""What trained weights do, measured: VAE reconstruction error in metres and a same-prompt style strip."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..data import HumanML3D, Style100
from ..motion import features_to_joints
from ..motion.metrics import foot_skating_ratio
from ..errors import InputError
from ..fileio import save_image
from ..motion.skeleton import MAX_FRAMES
from .data import unit_length


@torch.no_grad()
def vae_reconstruction_error(bundle, humanml3d_dir: str | Path, split: str = "test", limit: int = 200) -> dict:
    """Mean per-joint position error (m) of VAE mean reconstructions (global and root-relative), and the
    foot skating ratio of the originals and of the reconstructions (a VAE that skates caps every sample)."""
    ds = HumanML3D(humanml3d_dir, split=split)
    errs, rel, fsr_orig, fsr_rec = [], [], [], []
    for k, entry in enumerate(ds):
        if k >= limit:
            break
        n = unit_length(len(entry.features))
        x = torch.from_numpy(entry.features[:n])[None]
        mu, _ = bundle.vae.encode(bundle.normalize(x), torch.ones(1, n, dtype=torch.bool))
        recon = bundle.denormalize(bundle.vae.decode(mu))[0].numpy()
        a, b = features_to_joints(entry.features[:n]), features_to_joints(recon)
        errs.append(np.linalg.norm(a - b, axis=-1).mean())
        rel.append(np.linalg.norm((a - a[:, :1]) - (b - b[:, :1]), axis=-1).mean())
        fsr_orig.append(foot_skating_ratio(a))
        fsr_rec.append(foot_skating_ratio(b))
    return {"split": split, "clips": len(errs), "mpjpe_m": float(np.mean(errs)),
            "root_relative_mpjpe_m": float(np.mean(rel)), "foot_skating_ratio_original": float(np.mean(fsr_orig)),
            "foot_skating_ratio_reconstruction": float(np.mean(fsr_rec))}


def style_references(ds: Style100, styles, missing_ok: bool = False) -> dict[str, np.ndarray]:
    """The first clip on disk of each named style (at most 196 frames), as a style reference."""
    out = {}
    for style in styles:
        ids = [i for i in ds.ids_for_style(style) if i in ds] if style in ds.styles() else []
        if ids:
            out[style] = ds.get(ids[0]).features[:MAX_FRAMES]
        elif not missing_ok:
            raise InputError(str(ds.root), f"no clip of style {style!r}", expected=f"one of {', '.join(ds.styles())}",
                             found="none on disk")
    return out


def style_strip(bundle, style_dir: str | Path, out_png: str | Path, prompt: str = "a person walks forward.",
                styles: tuple[str, ...] = ("Crouched", "ArmsAboveHead", "Zombie", "LeanLeft", "WideLegs"),
                frames: int = 120, seed: int = 0, cfg=None) -> dict:
    """Render ``prompt`` unstylized and under each style (the first clip of that style as reference), one
    row each: the style's name, the reference clip (grey background) and the generated clip, same seed."""
    from PIL import Image, ImageDraw

    from ..diffusion.config import SamplerConfig
    from ..diffusion.generate import generate
    from ..data.style100 import content_caption
    from ..viz.render import strip_image

    ds = Style100(style_dir)
    found = style_references(ds, styles, missing_ok=True)
    names, refs = list(found), list(found.values())
    # each reference's caption, for a sampler that fits the reference under it (reference_fit_prompt "caption")
    captions = [None] + [content_caption(ds.info(next(i for i in ds.ids_for_style(n) if i in ds)).content)
                         for n in names]
    cfg = cfg or SamplerConfig()
    result = generate(bundle, [prompt] * (len(refs) + 1), [None] + refs, [frames] * (len(refs) + 1),
                      [seed] * (len(refs) + 1), cfg, style_captions=captions)
    size, label_w, ref_frames = 120, 110, 3
    gen = [strip_image(j, n_frames=6, size=size) for j in result.joints]
    ref_w = size * ref_frames
    sheet = Image.new("RGB", (label_w + ref_w + gen[0].width, size * len(gen)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for k, row in enumerate(gen):
        y = k * size
        draw.text((6, y + size // 2 - 12), "no style" if k == 0 else names[k - 1], fill=(0, 0, 0))
        draw.text((6, y + size // 2 + 2), "reference | generated" if k else "(text only)", fill=(110, 110, 110))
        if k:
            ref = strip_image(features_to_joints(refs[k - 1][:frames]), n_frames=ref_frames, size=size)
            grey = Image.new("RGB", ref.size, (232, 232, 232))
            sheet.paste(Image.blend(ref, grey, 0.35), (label_w, y))
        sheet.paste(row, (label_w + ref_w, y))
        draw.line([(0, y), (sheet.width, y)], fill=(200, 200, 200))
    out_png = Path(out_png)
    save_image(sheet, out_png)
    sims = [float(np.dot(a, b)) for a, b in zip(result.style_embeddings[1:], result.generated_style_embeddings[1:])]
    return {"png": str(out_png), "rows": ["no style"] + names, "prompt": prompt, "columns": "reference | generated",
            "style_cosine": dict(zip(names, sims))}


@torch.no_grad()
def generation_quality(bundle, corpus_dir: str | Path, prompts: int = 8,
                       styles: tuple[str, ...] = ("Crouched", "ArmsAboveHead", "Zombie", "LimpLeft"),
                       steps: int = 50, seed: int = 0) -> dict:
    """Foot skating and style match of sampled clips: the first caption of the first ``prompts`` test
    clips, unstylized and under each style (its first clip as reference), ``steps`` DDIM steps.

    Returns mean foot skating ratio unstylized / stylized / of the real test clips themselves, and the
    mean cosine between each stylized clip's f_θ embedding and its reference's.
    """
    from ..diffusion.config import SamplerConfig
    from ..diffusion.generate import generate

    corpus_dir = Path(corpus_dir)
    entries = [e for e, _ in zip(HumanML3D(corpus_dir / "humanml3d", split="test"), range(prompts))]
    refs = style_references(Style100(corpus_dir / "100style"), styles, missing_ok=True)
    texts = [e.captions[0].text for e in entries]
    lengths = [unit_length(len(e.features)) for e in entries]
    cfg = SamplerConfig(steps=steps)
    plain = generate(bundle, texts, None, lengths, [seed + i for i in range(len(texts))], cfg)
    fsr_plain = [foot_skating_ratio(j) for j in plain.joints]
    fsr_style, cos = [], []
    for ref in refs.values():
        out = generate(bundle, texts, [ref] * len(texts), lengths, [seed + i for i in range(len(texts))], cfg)
        fsr_style += [foot_skating_ratio(j) for j in out.joints]
        cos += [float(np.dot(a, b)) for a, b in zip(out.style_embeddings, out.generated_style_embeddings)]
    real = [foot_skating_ratio(features_to_joints(e.features[:n])) for e, n in zip(entries, lengths)]
    return {"prompts": len(texts), "styles": list(refs), "steps": steps,
            "foot_skating_ratio_unstylized": float(np.mean(fsr_plain)),
            "foot_skating_ratio_stylized": float(np.mean(fsr_style)) if fsr_style else None,
            "foot_skating_ratio_real": float(np.mean(real)),
            "style_cosine": float(np.mean(cos)) if cos else None}
