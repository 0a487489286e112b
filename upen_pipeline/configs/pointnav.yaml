include: default.yaml
eval: {task: pointnav, episode_set: pointnav-hard, steps: 500, snapshots: [500]}
