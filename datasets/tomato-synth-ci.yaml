# A small benchmark for the CI accuracy-regression suite (eval/suites/ci.toml): same generator, other seed.
name: tomato-synth-ci
description: >
  120 D405 frames like tomato-synth-v1, built in a few seconds so `make test` can score every stage.
generator:
  camera: d405
  z_range: [0.15, 0.8]
  noise_scale: 1.0
seed: 7
frames: 120
splits: {train: 0.5, val: 0.2, test: 0.3}
sha256: 28952e8757587e8e6ba5832e034906ed56ea8b3aaa32c70f3caad262535a227b
