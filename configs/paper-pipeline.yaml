# The paper's own pipeline: its SPL dataset was built with Polex (Schaefer et al.,
# ECMR 2019) in 30 x 30 m local maps, so here 02 detects with `polex` in that square (turned with
# the robot) and 03 observes a pole only where such a map could have reported it. A session map
# keeps poles seen in >= 3 local maps, as Polex's NCLT configuration does. Training keeps the
# study's budget rule and SL head (the paper's 30-epoch schedule is its own ablation,
# configs/paper-schedule.yaml).
#
#   spl reproduce --profile paper --config configs/paper-pipeline.yaml --run-id paper_pipeline
detect:
  method: polex
  extent: square
  square_m: 30.0
  map_min_support: 3
