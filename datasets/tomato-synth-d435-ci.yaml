# The second card's CI variant (eval/suites/ci-d435.toml): the generator of tomato-synth-d435 (D435 camera,
# 0.25-1.0 m), yet another seed, small enough for `make test`.
name: tomato-synth-d435-ci
description: >
  100 D435 frames like tomato-synth-d435 (another seed), built in a few seconds so `make test` checks the
  estimators on a second camera and distance range.
generator:
  camera: d435
  z_range: [0.25, 1.0]
  noise_scale: 1.0
labels:
  ee_radius_m: 0.040
  sweep_length_m: 0.25
seed: 31
frames: 100
splits: {train: 0.3, val: 0.2, test: 0.5}
fingerprint: tomato-synth-d435-ci.fingerprint.json.gz
