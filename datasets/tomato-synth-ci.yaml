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
# verified against tomato-synth-ci.fingerprint.json.gz (tomatovision dataset verify tomato-synth-ci)
fingerprint: tomato-synth-ci.fingerprint.json.gz
