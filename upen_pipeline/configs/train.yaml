# Training of the shipped occupancy-predictor ensemble (`make train`), sized for a small CPU machine:
# data generation on 2 workers, the 4 members trained 2 at a time, early stopping before max_epochs,
# and max_minutes as the hard cap.
include: default.yaml
seed: 0
predictor: {members: 4, base_channels: 8, downsample: 2, threads: 2}
train:
  train_scenes: 80
  val_scenes: 10
  episodes_per_scene: 2
  steps_per_episode: 200
  store_every: 10
  min_goal_distance: 2.0
  data_dir: runs/train/data
  workers: 2
  threads: 1
  # Of the scenes, per member: members disagree where only some have seen such a layout. 0.3 against
  # 0.5, on the same val crops: mean IoU of hidden cells 57.0 / 56.9 %, ECE 6.3 / 7.6 %; in the loop
  # (test, T = 200) the variance's Spearman with the error 0.50 / 0.37.
  bootstrap_fraction: 0.3
  subset_by: scene
  batch_size: 16
  lr: 1.0e-3
  weight_decay: 0.0
  max_epochs: 30
  patience: 3
  mirror_augment: true
  max_minutes: 32
