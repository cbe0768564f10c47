# tomatovision: `make evaluate` (set-up + main job) and `make test` (set-up + tests) on a fresh machine.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export YOLO_OFFLINE := 1
export YOLO_AUTOINSTALL := 0
export YOLO_CONFIG_DIR := $(CURDIR)/.cache/ultralytics
export MPLBACKEND := Agg
# Ray (the optional engine) never reports usage statistics: nothing reaches the network at run time
export RAY_USAGE_STATS_ENABLED := 0
# numpy/scipy work here is many small solves: BLAS threads only add contention on 2 cores
export OPENBLAS_NUM_THREADS := 1

# the exact versions CI tested (transitive ones included): requirements/lock*.txt, refreshed by `make lock`;
# pyproject.toml keeps the ranges for library users
LOCK := requirements/lock.txt
LOCK_YOLO := requirements/lock-yolo.txt
PIP_VERSION := 26.3.1
UV_VERSION := 0.13.15
ULTRALYTICS_VERSION := 8.4.190

.PHONY: install evaluate test fuzz bench regress chromium yolo weights weights-yolo lock

install: $(STAMP)

# open3d needs Debian's libusb-1.0-0; CI runs as root, so install it when it is missing.
$(STAMP): pyproject.toml $(LOCK)
	@if ! ldconfig -p | grep -q libusb-1.0.so.0; then \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq libusb-1.0-0; \
	  else echo "open3d needs libusb-1.0-0: run 'sudo apt-get install libusb-1.0-0'"; exit 1; fi; fi
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q pip==$(PIP_VERSION)
	$(BIN)/pip install -q -r $(LOCK)
	$(BIN)/pip install -q --no-deps --no-build-isolation -e .
	$(BIN)/pip check
	touch $(STAMP)

evaluate: install
	$(BIN)/tomatovision dataset build tomato-synth-v1
	$(BIN)/tomatovision dataset build tomato-real-v1
	$(BIN)/tomatovision dataset info tomato-synth-v1
	$(BIN)/tomatovision evaluate all

# the report test screenshots index.html in Debian's headless Chromium
chromium:
	@command -v chromium >/dev/null || { if [ "$$(id -u)" = 0 ]; then apt-get update -qq && \
	  apt-get install -y -qq chromium >/dev/null; else echo "install Debian's chromium for the report test"; fi; }

test: install chromium
	$(BIN)/python -m pytest tests

# property-based tests with fresh random examples (HYPOTHESIS_PROFILE=fuzz, tests/conftest.py): exploration,
# not CI; `make test` runs the same tests derandomized
fuzz: install
	HYPOTHESIS_PROFILE=fuzz $(BIN)/python -m pytest tests/data/test_loader_fuzz.py

regress: install
	$(BIN)/tomatovision dataset build tomato-synth-ci
	$(BIN)/tomatovision dataset build tomato-synth-d435-ci
	$(BIN)/tomatovision regress eval/suites/ci.toml
	$(BIN)/tomatovision regress eval/suites/ci-d435.toml

# optional, AGPL-3.0: ultralytics without its opencv-python (the project keeps opencv-python-headless)
yolo: install
	$(BIN)/pip install -q -r $(LOCK_YOLO)
	$(BIN)/pip install -q --no-deps ultralytics==$(ULTRALYTICS_VERSION)

# refresh the lock files from pyproject.toml's ranges (needs the package registry); commit the result
lock:
	test -x .cache/uv/bin/uv || { $(PY) -m venv .cache/uv && .cache/uv/bin/pip install -q uv==$(UV_VERSION); }
	for extras in "test:$(LOCK)" "test,yolo:$(LOCK_YOLO)"; do \
	  .cache/uv/bin/uv pip compile pyproject.toml requirements/build.in -q --python-version 3.11 \
	    --python-platform x86_64-manylinux_2_28 --custom-compile-command "make lock" \
	    $$(echo $${extras%%:*} | tr , '\n' | sed 's/^/--extra /') -o $${extras##*:} || exit 1; done

# retrain the shipped checkpoints and publish them to weights/ (threshold on tomato-synth-v1 val, metrics on its
# test split). faster-rcnn (the default, issue 21): ImageNet EfficientNet-Lite0 FPN on tomato-real-v1's train
# photos with 250 tomato-synth-v1 train frames per epoch, threshold on tomato-real-v1 val (CPU, 2 cores: see
# docs/models.md); the earlier from-scratch MobileNetV3 one, kept for comparison: the benchmark's train split,
# then tomato-synth-train (CPU, 2 cores: about 35 + 55 minutes); stem-seg: the benchmark's train split (CPU, 2 cores: 11 minutes);
# unet-seg: stem-seg's network with fruit edge / core outputs on the benchmark's train split, then with two more
# levels on it and tomato-synth-photo's (sim-to-real; CPU, 2 cores: about 20 + 30 minutes). On a lent
# accelerator: tools/device_train.sh (docs/models.md "Training on an accelerator")
weights: install
	$(BIN)/tomatovision dataset build tomato-synth-v1
	$(BIN)/tomatovision dataset build tomato-synth-train
	$(BIN)/tomatovision train faster-rcnn --data tomato-synth-v1 --epochs 26 --imgsz 384 --batch 4 --out .cache/train/faster-rcnn-mnv3 --resume
	$(BIN)/tomatovision train faster-rcnn --data tomato-synth-train --epochs 7 --imgsz 384 --batch 4 --lr 0.0005 --weights .cache/train/faster-rcnn-mnv3/model.pt --out .cache/train/faster-rcnn-ft --resume
	$(BIN)/tomatovision models publish faster-rcnn .cache/train/faster-rcnn-ft/model.pt --name faster-rcnn-mnv3-synth-v1 --data tomato-synth-v1 --no-default
	$(BIN)/tomatovision dataset build tomato-real-v1
	$(BIN)/tomatovision train faster-rcnn --data tomato-real-v1,tomato-synth-v1@250 --arch efficientnet_lite0_fpn --epochs 6 --imgsz 576 --scales 384,448,512,576,640 --mosaic 0.5 --batch 4 --lr 0.0005 --out .cache/train/frcnn-lite0-real --resume --no-progress
	$(BIN)/tomatovision models publish faster-rcnn .cache/train/frcnn-lite0-real/model.pt --name faster-rcnn-lite0-real-synth-v1 --data tomato-real-v1 --also tomato-synth-v1
	$(BIN)/tomatovision train stem-seg --data tomato-synth-v1 --epochs 16 --steps 30 --batch 8 --out .cache/train/stem-seg-f
	$(BIN)/tomatovision models publish stem-seg .cache/train/stem-seg-f/model.pt --name stem-seg-unet16f-synth-v1 --data tomato-synth-v1 --task segmentation --target-precision 0.8
	$(BIN)/tomatovision dataset build tomato-synth-photo
	$(BIN)/tomatovision train stem-seg --data tomato-synth-v1 --epochs 24 --steps 30 --batch 8 --lr 0.0015 --fruit-instances --ped-share 0.4 --depth-dropout 0.2 --init weights/stem-seg-unet16f-synth-v1.pt --out .cache/train/unet-seg --resume
	$(BIN)/tomatovision train stem-seg --data tomato-synth-v1,tomato-synth-photo --epochs 32 --steps 30 --batch 8 --lr 0.002 --levels 6 --fruit-instances --ped-share 0.4 --depth-dropout 0.2 --scale 0.5 1.6 --photo-aug --init .cache/train/unet-seg/model.pt --out .cache/train/unet-seg-mix --resume
	$(BIN)/tomatovision models publish unet-seg .cache/train/unet-seg-mix/model.pt --name unet-seg-w16l6-synth-photo-v1 --data tomato-synth-v1 --task segmentation --also tomato-synth-photo

# yolo-seg (needs the AGPL-3.0 extra): from scratch at 320 px on the benchmark, then fine-tuned at 480 px on
# tomato-synth-train, validated on the benchmark's val split (CPU: about 25 + 55 minutes)
weights-yolo: yolo
	$(BIN)/tomatovision dataset build tomato-synth-v1
	$(BIN)/tomatovision dataset build tomato-synth-train
	$(BIN)/tomatovision train yolo-seg --data tomato-synth-v1 --epochs 30 --imgsz 320 --batch 8 --out .cache/train/yolo-seg-n
	$(BIN)/tomatovision train yolo-seg --data tomato-synth-train --val-data tomato-synth-v1 --epochs 6 --imgsz 480 --batch 8 --warmup-epochs 0.5 --weights .cache/train/yolo-seg-n/model.pt --out .cache/train/yolo-seg-ft
	$(BIN)/tomatovision models publish yolo-seg .cache/train/yolo-seg-ft/model.pt --name yolo-seg-n-synth-v1 --data tomato-synth-v1 --train-data tomato-synth-train --task segmentation

bench: install
	$(BIN)/python -m tomatovision.bench
