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
