# The source paper's training schedule, as an ablation of the study's budget rule:
# a fixed 30 epochs (an epoch visits every training track once), no early stopping, and SL's
# plain linear classifier on the unit embedding. The validation and unseen hold-outs stay,
# so the test queries and landmarks are the same as the study's and the two compare paired.
#
#   spl train --profile paper --config configs/paper-schedule.yaml --run-id paper_schedule
#   spl evaluate --profile paper --config configs/paper-schedule.yaml --run-id paper_schedule
train:
  epochs: 30
  patience: 0
  sl_head: linear
