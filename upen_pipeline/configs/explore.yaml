include: default.yaml
eval: {task: explore, episode_set: explore, steps: 1000, snapshots: [500, 1000]}
