"""The style ladder: how much of a style survives each stage of the model (docs/fidelity.md).

For each style of the embedded corpus with a defining physical statistic
(:data:`~hyperlora_core.motion.style_stats.STYLE_STATISTIC`), clips of the style and Neutral clips with
the same contents (forward, backward, sideways walks) are carried up six rungs:

1. ``real``       the corpus clips: effect = mean stat(style) − mean stat(Neutral), the denominator;
2. ``vae``        their VAE reconstructions (encoder mean, decoded);
3. ``x0@t``       teacher-forced one-step x̂0 of the noised latents at a few timesteps, with the adapter
                  (the reference is another clip of the same style) and without; the baseline is the
                  Neutral clips' x̂0 without adapter. Also the latent MSE of x̂0, with vs without;
4. ``no_cfg``     full samples with w_text = w_style = 1 and no style guidance (v = v_ts);
5. ``cfg``        full samples at the sampler's CFG weights, no style guidance;
6. ``guided``     as 5 with style-encoder guidance;

and, optionally, named *variants*: further sampled rungs, each under its own sampler settings
(:attr:`LadderConfig.variants`), so several guidance rules are read on the same walks, seeds and reference fits.

On rungs 2 and 3 the effect is against the Neutral clips treated the same way; on rungs 4–6 against the
unstylized sample of the same prompt and seed. Every effect is reported as a ratio to the corpus's own
effect (1 = the full style, 0 = none), beside the style classifier's recognition of the reference style
(top-1 and top-5) where there is a clip to classify. Unseen styles (kept out of training) are reported
apart and never used to choose anything.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch

from ..data import Style100
from ..diffusion import SamplerConfig, generate
from ..diffusion.constraints import VAE_UNIT, decode_latents
from ..diffusion.generate import (encode_motion, encode_style_refs, fitted_references, make_sampler,
                                  style_film_tables, with_hypernetwork_tail)
from ..diffusion.schedule import DDIMSchedule
from ..diffusion.sampler import lengths_to_mask
from ..motion.recover import features_to_joints
from ..data.corpus.mixtures import Blend
from ..motion.style_stats import STATISTICS, STYLE_STATISTIC
from ..errors import InputError
from ..pipeline.config import field_hints
from ..pipeline.config_io import parse_flag_value
from ..data.style100 import content_caption

__all__ = ["LadderConfig", "StyleClips", "corpus_style_clips", "blend_style_clips", "run_ladder", "ladder_markdown",
           "parse_variant", "RUNGS"]

RUNGS = ("real", "vae", "x0", "no_cfg", "cfg", "guided")
WALK_CONTENTS = ("FW", "BW", "SW")


@dataclass(frozen=True)
class LadderConfig:
    clips_per_style: int = 6
    frames: int = 120  # generated clip length (the corpus walks are cut to it too)
    steps: int = 20
    timesteps: tuple[int, ...] = (500, 800, 980, 999)  # rung 3
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    seed: int = 0
    # Extra sampled rungs (name, sampler), measured as rungs 4-6 are; their steps are ``steps``. A reference fit is
    # made once per distinct fit setting and shared by every rung that has it (it costs far more than a sample).
    variants: tuple[tuple[str, SamplerConfig], ...] = ()

    def __post_init__(self) -> None:
        names = [n for n, _ in self.variants]
        for n in names:
            if not n or n in RUNGS or "/" in n or "@" in n or names.count(n) > 1:
                raise ValueError(f"LadderConfig.variants: expected unique names other than {RUNGS} without '/' or "
                                 f"'@', found {n!r}")


@dataclass
class StyleClips:
    """Denormalised ``(T, 263)`` clips of one style, their content codes and their classifier label."""

    style: str
    clips: list[np.ndarray]
    contents: list[str]
    seen: bool
    statistic: str | None = None  # default: the style's own (STYLE_STATISTIC); a blend's row names a parent's
    group: str | None = None  # the summary's group; default "seen" or "unseen"


def corpus_style_clips(style_dir, styles: Sequence[str] | None = None,
                       contents: Sequence[str] = WALK_CONTENTS) -> tuple[list[StyleClips], StyleClips]:
    """The ladder's clips from a 100STYLE-layout directory: every style with a defining statistic (or
    those in ``styles``), walks only, seen/unseen from the directory's ``unseen_styles.txt``; and Neutral."""
    ds = Style100(style_dir)
    unseen = set(ds.unseen_styles())
    wanted = [s for s in (styles or STYLE_STATISTIC) if s in STYLE_STATISTIC]
    by: dict[str, StyleClips] = {}
    for clip in ds:
        if clip.content not in contents or (clip.style not in wanted and clip.style != "Neutral"):
            continue
        sc = by.setdefault(clip.style, StyleClips(clip.style, [], [], clip.style not in unseen))
        sc.clips.append(clip.features)
        sc.contents.append(clip.content)
    missing = [s for s in wanted if s not in by]
    if styles is not None and missing:
        raise InputError(str(style_dir), "no walking clips of a requested style", field=missing[0],
                         expected=f"clips with content in {list(contents)}", found="none")
    if "Neutral" not in by:
        raise InputError(str(style_dir), "the style ladder needs Neutral clips", field="Neutral",
                         expected=f"clips of style Neutral with content in {list(contents)}", found="none")
    return [by[s] for s in wanted if s in by], by["Neutral"]


HELD_OUT_GROUP = "held out by the recipe"


def mark_held_out(styles: Sequence[StyleClips], held_out: Sequence[str], group: str = HELD_OUT_GROUP) -> list[str]:
    """Move the rows of styles a bundle's recipe kept out of training (a validation recipe's, on top of the
    corpus's unseen ones) out of the "seen" summary into ``group``: the corpus calls them seen, the bundle never
    trained on them. Returns the styles moved."""
    held = set(held_out)
    moved = []
    for sc in styles:
        if sc.style in held and sc.seen and sc.group is None:
            sc.seen, sc.group = False, group
            moved.append(sc.style)
    return moved


def blend_style_clips(style_dir, blends: Sequence[Blend], contents: Sequence[str] = WALK_CONTENTS,
                      group: str = "held-out blend") -> list[StyleClips]:
    """The ladder's rows for blended styles (:mod:`~hyperlora_core.data.corpus.mixtures`) written in ``style_dir``:
    one row per blend and parent with a defining statistic, measured on the blend's walks."""
    ds = Style100(style_dir)
    rows = []
    for blend in blends:
        ids = [i for i in ds.ids_for_style(blend.name) if ds.info(i).content in contents]
        if len(ids) < 2:
            raise InputError(str(style_dir), "a blend needs two walking clips (a target and a reference)",
                             field=blend.name, expected=f"clips with content in {list(contents)}", found=str(len(ids)))
        clips = [ds.get(i) for i in ids]
        for parent in blend.parents:
            if parent in STYLE_STATISTIC:
                rows.append(StyleClips(blend.name, [c.features for c in clips], [c.content for c in clips], True,
                                       statistic=STYLE_STATISTIC[parent], group=group))
    return rows


def _stat(name: str, feats: Sequence[np.ndarray]) -> np.ndarray:
    fn = STATISTICS[name][0]
    return np.array([fn(features_to_joints(f)) for f in feats])


def _caption(content: str) -> str:
    return content_caption(content)


@torch.no_grad()
def _latents(bundle, feats: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(z0, latent lengths, latent mask): each clip's VAE-mean latent."""
    z0, lat_len = encode_motion(bundle, list(feats), what="ladder clip")
    return z0, lat_len, lengths_to_mask(lat_len, z0.shape[1]).to(z0.device)


def _noised(schedule: DDIMSchedule, z0: torch.Tensor, t: int, seed: int) -> torch.Tensor:
    """z0 noised to level ``t`` with noise seeded by (seed, t)."""
    noise = torch.randn(z0.shape, generator=torch.Generator().manual_seed(seed + t))
    return schedule.add_noise(z0, noise, torch.full((z0.shape[0],), t, dtype=torch.long))


@torch.no_grad()
def _x0(bundle, schedule, z_t, t: int, texts, lmask, style=None) -> torch.Tensor:
    """The one-step prediction x̂0 at level ``t`` (prompt ``texts``; with the adapter when ``style`` is given)."""
    tt = torch.full((z_t.shape[0],), t, dtype=torch.long)
    tokens, tmask = bundle.text_encoder.encode(list(texts))
    film = None if style is None else bundle.hyperlora.stylized_film(style, tt, bundle.denoiser)
    v = schedule.output_to_v(z_t, bundle.denoiser(z_t, tt, tokens, tmask, lmask, film=film), tt)
    return schedule.predict_x0(z_t, v, tt) * lmask[:, :, None, None]


@torch.no_grad()
def _decode(bundle, z: torch.Tensor, lat_len: torch.Tensor) -> list[np.ndarray]:
    dec = bundle.denormalize(decode_latents(bundle.vae, z, lat_len)).cpu().numpy()
    return [dec[i, : int(lat_len[i]) * VAE_UNIT] for i in range(z.shape[0])]


def _recognition(classifier, feats: Sequence[np.ndarray], style: str) -> tuple[float, float]:
    if classifier is None or style not in classifier.classes:
        return float("nan"), float("nan")
    probs = classifier.predict(list(feats))
    k = classifier.classes.index(style)
    rank = (probs > probs[:, k : k + 1]).sum(axis=1)
    return float((rank < 1).mean()), float((rank < 5).mean())


def _cut(clip: np.ndarray, frames: int) -> np.ndarray:
    return clip[: min(len(clip), frames) // VAE_UNIT * VAE_UNIT]


def run_ladder(bundle, styles: Sequence[StyleClips], neutral: StyleClips, cfg: LadderConfig = LadderConfig(),
               classifier=None, log: Callable[[str], None] = print) -> dict:
    """Measure every rung for every style; returns a JSON-able report (see :func:`ladder_markdown`)."""
    schedule = DDIMSchedule.from_config(bundle.config.diffusion, cfg.sampler.steps_offset)
    n = cfg.clips_per_style
    neu = [_cut(c, cfg.frames) for c in neutral.clips[:n]]
    neu_texts = [_caption(c) for c in neutral.contents[:n]]
    z_neu, neu_len, neu_mask = _latents(bundle, neu)
    neu_vae = _decode(bundle, z_neu, neu_len)
    rows = []
    neutral_x0 = {t: _decode(bundle, _x0(bundle, schedule, _noised(schedule, z_neu, t, cfg.seed), t, neu_texts,
                                         neu_mask), neu_len) for t in cfg.timesteps}
    samplers = {
        "no_cfg": cfg.sampler.replace(steps=cfg.steps, w_text=1.0, w_style=1.0, w_text_stylized=None,
                                      style_guidance=False),
        "cfg": cfg.sampler.replace(steps=cfg.steps, style_guidance=False),
        "guided": cfg.sampler.replace(steps=cfg.steps, style_guidance=True),
        **{name: v.replace(steps=cfg.steps) for name, v in cfg.variants},
    }
    for sc in styles:
        stat = sc.statistic or STYLE_STATISTIC[sc.style]
        clips = [_cut(c, cfg.frames) for c in sc.clips[:n]]
        texts = [_caption(c) for c in sc.contents[:n]]
        m = len(clips)
        # each clip's reference: the next clip of the same style (different content where the list has it)
        refs = [sc.clips[(i + 1) % len(sc.clips)] for i in range(m)]
        corpus = float(_stat(stat, clips).mean() - _stat(stat, neu).mean())
        row = {"style": sc.style, "seen": sc.seen, "group": sc.group or ("seen" if sc.seen else "unseen"),
               "statistic": stat, "unit": STATISTICS[stat][1],
               "corpus_effect": corpus, "clips": m, "ratio": {}, "effect": {}, "top1": {}, "top5": {},
               "ratio_ci95": {}}

        def put(rung: str, effect: float, feats=None):
            row["effect"][rung] = effect
            row["ratio"][rung] = effect / corpus if corpus else float("nan")
            if feats is not None:
                row["top1"][rung], row["top5"][rung] = _recognition(classifier, feats, sc.style)

        put("real", corpus, clips)
        z0, lat_len, lmask = _latents(bundle, clips)
        rec = _decode(bundle, z0, lat_len)
        put("vae", float(_stat(stat, rec).mean() - _stat(stat, neu_vae).mean()), rec)
        s = encode_style_refs(bundle, refs)
        row["x0_mse"] = {}
        for t in cfg.timesteps:
            z_t = _noised(schedule, z0, t, cfg.seed)
            base = float(_stat(stat, neutral_x0[t]).mean())
            for tag, style in (("adapter", s), ("backbone", None)):
                x0 = _x0(bundle, schedule, z_t, t, texts, lmask, style)
                put(f"x0@{t}/{tag}", float(_stat(stat, _decode(bundle, x0, lat_len)).mean() - base))
                err = ((x0 - z0) ** 2).sum() / (lmask.sum() * z0.shape[2] * z0.shape[3])
                row["x0_mse"][f"{t}/{tag}"] = float(err)
        seeds = [cfg.seed + i for i in range(m)]
        lengths = [len(c) for c in clips]
        # A reference fit's tables depend on the steps and the fit only: fitted once per distinct fit setting
        # (each reference under its content's caption, for reference_fit_prompt="caption") and shared by the rungs.
        ref_caps = [_caption(sc.contents[(i + 1) % len(sc.clips)]) for i in range(m)]
        fitted: dict[tuple, list] = {}
        for rung, scfg in samplers.items():
            key = _fit_key(scfg)
            kwargs = {}
            if key is not None:
                scfg_sampler = make_sampler(bundle, scfg)
                if key not in fitted:  # the fit covers every step; each rung splices in f_ψ's after its until
                    whole = make_sampler(bundle, dataclasses.replace(scfg, reference_fit_until=1.0))
                    fitted[key] = style_film_tables(bundle, whole, refs, s, ref_caps)
                kwargs = {"style_embeddings": s,
                          "film_tables": with_hypernetwork_tail(scfg_sampler, fitted[key], s)}
                if scfg.reference_fit_gate:  # how many of the walks' references the gate sent to the fit
                    row.setdefault("fitted_refs", {})[rung] = int(fitted_references(bundle, scfg, s).sum())
            styl = generate(bundle, texts, refs, lengths, seeds, scfg, **kwargs)
            plain = generate(bundle, texts, None, lengths, seeds, scfg)
            diffs = _stat(stat, styl.features) - _stat(stat, plain.features)  # one per walk, same seed
            put(rung, float(diffs.mean()), styl.features)
            row["ratio_ci95"][rung] = _paired_half_width(diffs) / abs(corpus) if corpus else float("nan")
        log(f"{sc.style:14s} {stat:17s} corpus {corpus:+.3f} " + " ".join(
            f"{k} {v:+.2f}" for k, v in row["ratio"].items() if "/" not in k or k.endswith("adapter"))
            + "".join(f" fitted[{k}] {v}/{m}" for k, v in row.get("fitted_refs", {}).items()))
        rows.append(row)
    variants = {name: v.replace(steps=cfg.steps).to_dict() for name, v in cfg.variants}  # as they were run
    return {"config": {"clips_per_style": n, "frames": cfg.frames, "steps": cfg.steps,
                       "timesteps": list(cfg.timesteps), "sampler": cfg.sampler.to_dict(),
                       **({"variants": variants} if variants else {})},
            "rows": rows, "summary": _summary(rows, cfg.timesteps, list(variants))}


def _paired_half_width(diffs: np.ndarray) -> float:
    """Half-width of the normal 95 % interval of the mean of per-walk paired differences (NaN for fewer than 2):
    how far a sampled rung's effect could move with other walks and seeds. The corpus effect's own spread is not in
    it."""
    if len(diffs) < 2:
        return float("nan")
    return float(1.96 * np.std(diffs, ddof=1) / np.sqrt(len(diffs)))


def _fit_key(sampler: SamplerConfig) -> tuple | None:
    """What a reference fit's tables depend on (None: no fit, f_ψ's tables)."""
    if not sampler.reference_fit_steps:
        return None
    return (sampler.steps, sampler.steps_offset, sampler.reference_fit_steps, sampler.reference_fit_lr,
            sampler.reference_fit_batch, sampler.reference_fit_seed, sampler.reference_fit_prompt,
            float(sampler.reference_fit_prior), sampler.fit_draw_levels(), sampler.reference_fit_gate)


def parse_variant(text: str, base: SamplerConfig) -> tuple[str, SamplerConfig]:
    """``"NAME:field=value,field=value"`` → (NAME, ``base`` with those SamplerConfig fields changed).

    The variant is a sampled rung with style guidance on unless it sets ``style_guidance=false``."""
    name, sep, body = text.partition(":")
    name = name.strip()
    if not sep or not name or not body.strip():
        raise InputError("--variant", "bad ladder variant", field=text,
                         expected="NAME:field=value[,field=value]", found=repr(text))
    hints = field_hints(SamplerConfig)
    changes: dict = {"style_guidance": True}
    for item in body.split(","):
        key, eq, value = (part.strip() for part in item.partition("="))
        if not eq or key not in hints:
            raise InputError("--variant", "bad ladder variant setting", field=f"{name}.{key or item}",
                             expected="field=value with field one of " + ", ".join(hints), found=repr(item))
        changes[key] = parse_flag_value(value, hints[key], f"{name}.{key}")  # as a --sampler.KEY flag is read
    try:
        return name, base.replace(**changes)
    except ValueError as exc:
        raise InputError("--variant", "bad ladder variant setting", field=name, expected="valid sampler settings",
                         found=str(exc)) from None


def _nanmean(values: Sequence[float]) -> float:
    arr = np.asarray(values, dtype=np.float64)
    return float(arr[~np.isnan(arr)].mean()) if (~np.isnan(arr)).any() else float("nan")


def _group(row: dict) -> str:
    return row.get("group") or ("seen" if row["seen"] else "unseen")  # reports written before groups: seen flag


def _summary(rows: list[dict], timesteps: Sequence[int], variants: Sequence[str] = ()) -> dict:
    rungs = ["vae"] + [f"x0@{t}/adapter" for t in timesteps] + [f"x0@{t}/backbone" for t in timesteps] \
        + ["no_cfg", "cfg", "guided", *variants]
    out = {}
    groups = list(dict.fromkeys(["seen", "unseen"] + [_group(r) for r in rows]))
    for group in groups:
        sel = [r for r in rows if _group(r) == group]
        if not sel:
            continue
        med = {k: float(np.median([r["ratio"][k] for r in sel])) for k in rungs}
        rec = {f"top{k}": {r: _nanmean([row[f"top{k}"].get(r, np.nan) for row in sel])
                           for r in ("real", "vae", "no_cfg", "cfg", "guided", *variants)} for k in (1, 5)}
        lost = next((k for k in ("vae", "no_cfg", "cfg", "guided") if med[k] < 0.5), None)
        out[group] = {"median_ratio": med, **rec, "first_rung_below_half": lost}
    return out


def ladder_markdown(report: dict) -> str:
    """The report as Markdown tables: effect ratios per style and rung, recognition, x̂0 errors."""
    ts = report["config"]["timesteps"]
    variants = list(report["config"].get("variants", {}))
    cols = ["vae"] + [f"x0@{t}/adapter" for t in ts] + ["no_cfg", "cfg", "guided", *variants]
    head = ["style", "statistic", "corpus effect"] + [c.replace("/adapter", " +A") for c in cols] \
        + [f"x0@{ts[-1]} no A", "top-1 real/vae/cfg/guided"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in report["rows"]:
        rec = "/".join("—" if np.isnan(r["top1"].get(k, np.nan)) else f"{100 * r['top1'][k]:.0f}%"
                       for k in ("real", "vae", "cfg", "guided"))
        cells = [r["style"] + ("" if _group(r) == "seen" else f" ({_group(r)})"), r["statistic"],
                 f"{r['corpus_effect']:+.3f} {r['unit']}"] + [f"{r['ratio'][c]:+.2f}" for c in cols] \
            + [f"{r['ratio'][f'x0@{ts[-1]}/backbone']:+.2f}", rec]
        lines.append("| " + " | ".join(cells) + " |")
    sampled = ["no_cfg", "cfg", "guided", *variants]
    if all("ratio_ci95" in r for r in report["rows"]):  # reports written before the intervals have none
        lines += ["", "Sampled rungs' ratios with the 95 % interval over the walks (paired by seed; the corpus "
                  "effect's own spread not included):", "",
                  "| style | " + " | ".join(sampled) + " |", "|" + "---|" * (len(sampled) + 1)]
        for r in report["rows"]:
            lines.append("| " + r["style"] + " | " + " | ".join(
                f"{r['ratio'][k]:+.2f} ± {r['ratio_ci95'][k]:.2f}" for k in sampled) + " |")
    lines.append("")
    for group, s in report["summary"].items():
        med = s["median_ratio"]
        lines.append(f"- {group} styles, median effect ratio: " + ", ".join(
            f"{k} {med[k]:+.2f}" for k in ["vae"] + [f"x0@{t}/adapter" for t in ts] + ["no_cfg", "cfg", "guided",
                                                                                      *variants])
            + f"; first rung below 0.5: {s['first_rung_below_half'] or 'none'}")
        for k in ("top1", "top5"):
            if all(np.isnan(v) for v in s[k].values()):
                continue  # no classifier, or one that does not know these styles (blends)
            lines.append(f"- {group} styles, classifier {k[:3]}-{k[3:]} of the reference style: " + ", ".join(
                f"{r} {100 * v:.0f}%" for r, v in s[k].items()))
    lines.append("")
    lines.append("x̂0 latent MSE (with adapter / backbone only), mean over styles: " + ", ".join(
        f"t={t}: {np.mean([r['x0_mse'][f'{t}/adapter'] for r in report['rows']]):.3f} / "
        f"{np.mean([r['x0_mse'][f'{t}/backbone'] for r in report['rows']]):.3f}" for t in ts))
    return "\n".join(lines) + "\n"
