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
    row each: the style's name with its defining statistic (generated, and the reference's), the reference
    clip (grey background) and the generated clip, same seed.

    Every pose is drawn body-aligned from the front and from the side (viz.render.pose_sheet) on one scale in
    metres for the whole sheet: a camera fixed in the world showed sideways styles (LeanLeft, WideLegs) only
    when a clip happened to face it, and a per-row scale hid a crouch (docs/fidelity.md)."""
    from PIL import Image, ImageDraw

    from ..diffusion.config import SamplerConfig
    from ..diffusion.generate import generate
    from ..data.style100 import content_caption
    from ..motion.style_stats import STATISTICS, STYLE_STATISTIC
    from ..viz.render import pose_sheet

    ds = Style100(style_dir)
    found = style_references(ds, styles, missing_ok=True)
    names, refs = list(found), list(found.values())
    # each reference's caption, for a sampler that fits the reference under it (reference_fit_prompt "caption")
    captions = [None] + [content_caption(ds.info(next(i for i in ds.ids_for_style(n) if i in ds)).content)
                         for n in names]
    cfg = cfg or SamplerConfig()
    result = generate(bundle, [prompt] * (len(refs) + 1), [None] + refs, [frames] * (len(refs) + 1),
                      [seed] * (len(refs) + 1), cfg, style_captions=captions)
    ref_joints = [features_to_joints(r[:frames]) for r in refs]
    height_m = 1.08 * max(float(j[..., 1].max()) for j in [*result.joints, *ref_joints])
    size, label_w, ref_poses, gen_poses = 120, 170, 2, 4
    gen = [pose_sheet(j, n_frames=gen_poses, height=size, height_m=height_m) for j in result.joints]
    ref_sheets = [pose_sheet(j, n_frames=ref_poses, height=size, height_m=height_m) for j in ref_joints]
    ref_w = (ref_sheets[0] if ref_sheets else
             pose_sheet(result.joints[0], n_frames=ref_poses, height=size, height_m=height_m)).width
    sheet = Image.new("RGB", (label_w + ref_w + gen[0].width, size * len(gen) + 16), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    draw.text((6, 2), f"{prompt!r}, seed {seed}; each pose from the front and from the side, "
                      f"one scale ({height_m:.2f} m floor to top)", fill=(80, 80, 80))
    statistics = {}
    for k, row in enumerate(gen):
        y = 16 + k * size
        draw.text((6, y + size // 2 - 20), "no style" if k == 0 else names[k - 1], fill=(0, 0, 0))
        draw.text((6, y + size // 2 - 6), "reference | generated" if k else "(text only)", fill=(110, 110, 110))
        if k:
            stat = STYLE_STATISTIC.get(names[k - 1])
            if stat is not None:
                fn, unit = STATISTICS[stat][0], STATISTICS[stat][1]
                gen_v, ref_v, plain_v = fn(result.joints[k]), fn(ref_joints[k - 1]), fn(result.joints[0])
                statistics[names[k - 1]] = {"statistic": stat, "generated": gen_v, "reference": ref_v,
                                            "text_only": plain_v}
                draw.text((6, y + size // 2 + 8), f"{stat}: {gen_v:.2f} {unit}", fill=(0, 0, 0))
                draw.text((6, y + size // 2 + 22), f"ref {ref_v:.2f}, no style {plain_v:.2f}", fill=(110, 110, 110))
            ref = ref_sheets[k - 1]
            grey = Image.new("RGB", ref.size, (232, 232, 232))
            sheet.paste(Image.blend(ref, grey, 0.35), (label_w, y))
        sheet.paste(row, (label_w + ref_w, y))
        draw.line([(0, y), (sheet.width, y)], fill=(200, 200, 200))
    draw.line([(label_w + ref_w - 1, 16), (label_w + ref_w - 1, sheet.height)], fill=(60, 60, 60), width=2)
    out_png = Path(out_png)
    save_image(sheet, out_png)
    sims = [float(np.dot(a, b)) for a, b in zip(result.style_embeddings[1:], result.generated_style_embeddings[1:])]
    return {"png": str(out_png), "rows": ["no style"] + names, "prompt": prompt, "columns": "reference | generated",
            "views": "body-aligned front and side, one scale", "style_cosine": dict(zip(names, sims)),
            "style_statistics": statistics}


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
