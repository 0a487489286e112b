# The paper's noisy setting: LoCoBot actuation noise (multiplier 0.5) and ANS odometry noise.
include: default.yaml
noise: {actuation: true, actuation_multiplier: 0.5, odometry: true, noise_level: 1.0}
slam: {mode: slam}
# The true pose is what the noisy setting takes away: no gps / compass observation.
sensor: {pose_observation: false}
