# The twin as it was before lost ground (ground patches that return nothing, twin.ground_loss_share)
# became the default: every ground triangle
# returns (up to the signal threshold and the random dropout). The results measured before that
# switch (the paper and seasons tables of the earlier README, `git show 4d0998d:README.md`) were
# computed on this twin:
#
#   spl synth --profile paper --config configs/twin-before-ground-loss.yaml --root data/twin/paper_before_ground_loss
#
# and the same --config and --root on every later stage. It is the sensitivity table's
# "returns as before" variant (docs/results.md, "The verdict under the twin's known errors").
twin:
  ground_loss_share: [0.0]
