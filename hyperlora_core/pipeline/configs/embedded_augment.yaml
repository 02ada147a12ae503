# The embedded default of jobs/augment.py: prompts from the embedded procedural corpus (its test
# split), style references from its 100STYLE-layout set, the shipped weights. Sized to finish in about
# a minute on 2 CPUs; drop the counts to run the whole cross product.
out: out/augment
prompt_source: embedded
style_source: embedded
weights: embedded
prompts: 6
styles: 4
variants: 2
steps: 20
batch_size: 16
shard_size: 16
# The shipped bundle's own CFG weights, chosen on seen styles (docs/fidelity.md): at the paper's
# 7.5 / 1.5 the text term drowns the style; 3 / 2 keeps it with more of the text than 1.5 / 2.
# Foot-contact guidance at the measured step: stylized foot skating 0.432 -> 0.067 (docs/fidelity.md).
# Each reference fitted at sampling time (300 Adam steps under its caption, ~30 s a reference on one thread,
# cached), and text CFG inside the stylized model at w_text 2 for the style rows: seen top-5 84.8 %, unseen
# 68.8 % against 41.8 under f_ψ (hyperlora_core/weights; docs/fidelity.md, "The w_text dial inside the stylized
# model"). w_style is not read under style_cfg stylized. Only references outside the bundle's trained styles are
# fitted; those inside keep f_ψ's factors (reference_fit_gate; docs/fidelity.md, "The reference-fit gate").
sampler:
  w_text: 3.0
  w_style: 2.0
  foot_lambda: 1.0
  style_cfg: stylized
  w_text_stylized: 2.0
  reference_fit_steps: 300
  reference_fit_prompt: caption
  reference_fit_gate: true
