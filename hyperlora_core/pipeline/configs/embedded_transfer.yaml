# The embedded default of jobs/transfer.py: restyle clips of the embedded corpus's test split with
# its style references and the shipped weights; each clip keeps its own caption as the target text.
out: out/transfer
source: embedded
style_source: embedded
weights: embedded
sources: 6
styles: 4
steps: 20
batch_size: 12
shard_size: 12
# The shipped bundle's own CFG weights, chosen on seen styles (docs/fidelity.md): at the paper's
# 7.5 / 1.5 the text term drowns the style; 3 / 2 keeps it with more of the text than 1.5 / 2.
# Foot-contact guidance and style guidance through the decoded motion, as in the augment job: on its 24 default
# clips FSR 0.508 -> 0.146, the reference recognised in 79.2 -> 87.5 % of rows, the root 1.52 -> 0.92 m from the
# source's on average (docs/fidelity.md, "The transfer job").
sampler:
  w_text: 3.0
  w_style: 2.0
  foot_lambda: 1.0
  guidance_space: motion
  guidance_lambda: 3.0
