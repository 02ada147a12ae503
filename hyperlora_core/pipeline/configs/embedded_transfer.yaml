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
# Foot-contact guidance, as in the augment job (docs/fidelity.md, "The transfer job").
sampler:
  w_text: 3.0
  w_style: 2.0
  foot_lambda: 1.0
