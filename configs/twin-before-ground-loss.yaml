# The twin as it was before issue #29's lost ground became the default: every ground triangle
# returns (up to the signal threshold and the random dropout). The README's results measured before
# that switch (the paper and seasons tables, issues #25-#28) were computed on this twin:
#
#   spl synth --profile paper --config configs/twin-before-ground-loss.yaml --root data/twin/paper_before_ground_loss
#
# and the same --config and --root on every later stage. It is the sensitivity table's
# "returns as before" variant (README, "The verdict under the twin's known errors").
twin:
  ground_loss_share: [0.0]
