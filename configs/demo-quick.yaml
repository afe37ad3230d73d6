# algt demo --quick: the demo configuration for a ~3.5 minute first look (weaker by design).
base: demo.yaml
train:
  val_every: 0
  ckpt_every: 0
  log_every: 10
stages:
  - {name: paths, steps: 600, losses: {}, freeze_regressor: false}
