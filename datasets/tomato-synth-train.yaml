# Training data for the shipped model-zoo checkpoints (make weights): same generator as tomato-synth-v1,
# another seed, every frame in the train split. The benchmark's own val / test splits stay unseen by training.
name: tomato-synth-train
description: >
  1600 D405 frames like tomato-synth-v1 (seed 1001), all in the train split, for training the model zoo.
generator:
  camera: d405
  z_range: [0.15, 0.8]
  noise_scale: 1.0
seed: 1001
frames: 1600
splits: {train: 1.0}
# verified against tomato-synth-train.fingerprint.json.gz (tomatovision dataset verify tomato-synth-train)
fingerprint: tomato-synth-train.fingerprint.json.gz
