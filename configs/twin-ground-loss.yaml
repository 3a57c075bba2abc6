# The twin with lost ground (issue #29 item 1): a quarter of every session's ground returns
# nothing, in patches of ~1 m (the sigma of the smoothed noise thresholded into them), as fitted
# by scripts/fit_ground_loss.py to the real NCLT scan of 2012-01-15: its five lowest lasers return
# on >= 90 % of the firings in 57.5 % of their 10-degree stretches, on <= 10 % in 10.6 %, in between
# in 31.9 %. Only the real scan's statistics were fitted, never a recall. Not the default: what it
# changes in the verdict is not measured yet (issue #29 item 5).
#
#   spl synth --profile seasons --config configs/twin-ground-loss.yaml --root data/twin/seasons_ground_loss
twin:
  ground_loss_share: [0.25]
  ground_loss_patch_m: 1.0
