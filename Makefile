# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
# Both create or refresh .venv from the pinned files in requirements/; with nothing changed, nothing is reinstalled.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: demo test lint models held-out clean-venv gpu bench-gpu simd

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

PIP_STAMP := $(VENV)/.installed-requirements
TF2_STAMP := $(VENV)/.installed-tf2_msgs

$(PIP_STAMP): $(BIN)/python requirements/runtime.txt requirements/training.txt requirements/build.txt requirements/cluster.txt \
		requirements/dev.txt setup.py setup.cfg
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements/dev.txt
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $@

# tf2_msgs/msg/TFMessage (/tf, /tf_static): the distro's where it imports, else built from interfaces/tf2_msgs
# with the rosidl generators of requirements/build.txt and copied into .venv (20 to 50 s here, once).
$(TF2_STAMP): $(PIP_STAMP) interfaces/install_tf2_msgs.py interfaces/tf2_msgs/package.xml \
		interfaces/tf2_msgs/CMakeLists.txt interfaces/tf2_msgs/msg/TFMessage.msg
	$(BIN)/python interfaces/install_tf2_msgs.py
	touch $@

$(STAMP): $(PIP_STAMP) $(TF2_STAMP)
	touch $@

# The suite on every core, up to 4 (pytest-xdist; TEST_WORKERS=1 runs it in one process): a test module's
# tests stay on one worker (--dist loadfile), so a module's started node or exported model is made once.
TEST_WORKERS ?= $(shell n=$$(nproc 2>/dev/null || echo 1); [ $$n -gt 4 ] && n=4; echo $$n)

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q test -n $(TEST_WORKERS) --dist loadfile

lint: $(STAMP)
	$(BIN)/ruff check .

demo: $(STAMP)
	$(BIN)/python -m epmf_ros.tools.demo

# `make gpu`: onnxruntime-gpu with the CUDA 12, cuDNN and TensorRT wheels (requirements/gpu.txt) in place of the
# CPU onnxruntime (both install the `onnxruntime` module, so the CPU one goes first). `make test` and CI never
# do this; after requirements change, `make test` puts the CPU onnxruntime back: run `make gpu` again.
GPU_STAMP := $(VENV)/.installed-gpu

$(GPU_STAMP): $(STAMP) requirements/gpu.txt
	$(BIN)/pip uninstall --quiet --yes onnxruntime onnxruntime-gpu  # a CPU reinstall may have overwritten its files
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements/gpu.txt
	touch $@

gpu: $(GPU_STAMP)

# `make simd` (optional, the CPU route): Pillow-SIMD built from its pinned sdist with AVX2, in Pillow's place
# (the same `PIL` module; its antialiased resize paints the CPU route's camera tensors, byte for byte as
# Pillow's, about 4.8x faster here). After the pinned set and with --no-deps, so matplotlib's own `pillow`
# requirement does not put Pillow back. Needs a C compiler and the libjpeg and zlib headers (Debian/Ubuntu:
# apt-get install libjpeg-dev zlib1g-dev). `make test` and CI stay on Pillow; after requirements change,
# `make test` reinstalls Pillow: run `make simd` again. `epmf bench preprocess` and the node's start-up line
# say which PIL runs. AVX2 only: a CPU without it gets "illegal instruction", so build it where it runs.
PILLOW_SIMD := pillow-simd==12.1.1.post0
SIMD_STAMP := $(VENV)/.installed-simd

$(SIMD_STAMP): $(STAMP)
	$(BIN)/pip uninstall --quiet --yes pillow pillow-simd
	CC="$${CC:-cc} -mavx2" $(BIN)/pip install --quiet --disable-pip-version-check --no-deps --force-reinstall \
		--no-binary :all: $(PILLOW_SIMD)
	$(BIN)/python -c "import PIL.Image, PIL; print('PIL', PIL.__version__)"
	touch $@

simd: $(SIMD_STAMP)

# `make bench-gpu`: on a machine with an NVIDIA GPU, the table of README's "GPU" section (about 8 minutes).
# Where onnxruntime-gpu cannot be installed, run the torch rows from the checkout instead (numpy and torch
# are all they need; ../shared/realdata beside the checkout):
#   PYTHONPATH=. python3 -m epmf_ros.tools.bench_gpu --backend torch
# The GPU check runs first, with the bare python and no venv: without a GPU nothing is installed (exit 2).
bench-gpu:
	@PYTHONPATH=. $(PYTHON) -m epmf_ros.tools.bench_gpu --check-gpu
	$(MAKE) --no-print-directory gpu
	$(BIN)/python -m epmf_ros.tools.bench_gpu $(BENCH_GPU_ARGS)

# `make models`: the shipped models from nothing, about 1 h 45 min here (models/README.md): simulator data with
# the rare classes placed three times as often (training seed 0, validation seed 1), EPMF `small` (camera
# stream of width 16) and the LiDAR-only baseline trained side by side (one core each), both exported, scored
# per distance on the validation sequence and on held-out bags (seeds the training never saw) of the default
# simulator and of the rare-class one the training data came from.
DATA := data/synthetic_rare/sequences
HELD_OUT := 3001 3002 3003 3004
SHIPPED := --rig config/synthetic.yaml --model models/epmf_synthetic.onnx --model models/lidar_only_synthetic.onnx

$(DATA)/00/sim.json: | $(STAMP)
	$(BIN)/epmf sim dataset --instant-sweep --rig config/synthetic.yaml --seed 0 --frames 600 --sequence 00 --rare 3 --out data/synthetic_rare

$(DATA)/01/sim.json: | $(STAMP)
	$(BIN)/epmf sim dataset --instant-sweep --rig config/synthetic.yaml --seed 1 --frames 100 --sequence 01 --rare 3 --out data/synthetic_rare

data/held_out/%/metadata.yaml: | $(STAMP)
	$(BIN)/epmf sim bag --instant-sweep --rig config/synthetic.yaml --seed $* --frames 50 --out data/held_out/$* --no-progress

data/held_out_rare/%/metadata.yaml: | $(STAMP)
	$(BIN)/epmf sim bag --instant-sweep --rig config/synthetic.yaml --seed $* --frames 50 --rare 3 --out data/held_out_rare/$* \
		--no-progress

models: $(STAMP) $(DATA)/00/sim.json $(DATA)/01/sim.json
	$(BIN)/epmf train --config config/train_synthetic.yaml & fusion=$$!; \
	$(BIN)/epmf train --config config/train_synthetic_lidar_only.yaml & lidar=$$!; \
	wait $$fusion && wait $$lidar
	$(BIN)/epmf export --checkpoint runs/synthetic_epmf_small/best.pt --out models/epmf_synthetic.onnx --verify
	$(BIN)/epmf export --checkpoint runs/synthetic_lidar_only_small/best.pt --out models/lidar_only_synthetic.onnx --verify
	$(MAKE) held-out

# The model card's tables: both shipped models on the validation sequence and on the held-out bags.
held-out: $(STAMP) $(DATA)/01/sim.json $(HELD_OUT:%=data/held_out/%/metadata.yaml) \
		$(HELD_OUT:%=data/held_out_rare/%/metadata.yaml)
	$(BIN)/epmf eval --dataset $(DATA)/01 $(SHIPPED) --report runs/validation --no-progress
	$(BIN)/epmf eval $(HELD_OUT:%=--bag data/held_out/%) $(SHIPPED) --report runs/held_out --workers 2 --no-progress
	$(BIN)/epmf eval $(HELD_OUT:%=--bag data/held_out_rare/%) $(SHIPPED) --report runs/held_out_rare --workers 2 \
		--no-progress

clean-venv:
	rm -rf $(VENV)
