include: default.yaml
eval: {task: explore, scenes: "test:0", episodes: 1, steps: 200}
