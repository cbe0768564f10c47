# The default benchmark: procedural RGB-D greenhouse frames with exact 3D labels.
name: tomato-synth-v1
description: >
  Eye-in-hand RealSense D405 views (640x480) of tomato trusses at 0.15-0.8 m: main stem, trusses,
  peduncles, calyces, occluding leaves; cherry, round and oblate fruit, red / orange / green.
generator:
  camera: d405
  z_range: [0.15, 0.8]
  noise_scale: 1.0
seed: 20261213
frames: 400
splits: {train: 0.7, val: 0.15, test: 0.15}
# verified against tomato-synth-v1.fingerprint.json.gz (tomatovision dataset verify tomato-synth-v1)
fingerprint: tomato-synth-v1.fingerprint.json.gz
