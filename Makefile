# tt3d: every target creates .venv when missing and installs the package into it.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
DEMO   := data/camcube_container.pcd

.PHONY: demo test bench fuzz lint syslibs pcltools clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 10), "tt3d needs Python >= 3.10"'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,cluster]'
	@touch $(STAMP)

# Open3D needs libusb-1.0 at import. Install it with apt when we are root; otherwise say how.
syslibs:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing libusb-1.0-0 (needed by Open3D)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null; \
	  else \
	    echo "Open3D needs libusb-1.0: run 'sudo apt-get install libusb-1.0-0' (Debian/Ubuntu) and retry"; exit 1; \
	  fi; \
	fi

# PCL's command-line tools and CloudCompare let the tests check that the field's own tools
# read our files (tests/test_clients.py; each test skips where its client is absent).
pcltools:
	@if ! command -v pcl_convert_pcd_ascii_binary >/dev/null && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  echo "installing pcl-tools (PCL's own reader, used by the client tests)"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq pcl-tools >/dev/null) || echo "pcl-tools not installed: those tests will skip"; \
	fi
	@if ! command -v CloudCompare >/dev/null && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  echo "installing cloudcompare (its command line reads our PLY in the client tests)"; \
	  (DEBIAN_FRONTEND=noninteractive apt-get install -y -qq cloudcompare >/dev/null) || echo "cloudcompare not installed: those tests will skip"; \
	fi

demo: $(STAMP) syslibs
	@mkdir -p out
	$(VENV)/bin/tt3d score $(DEMO) -o out/camcube_container.tt3d.ply \
	  --map out/camcube_container.tt3d.map.png --force
	@echo "open out/camcube_container.tt3d.map.png (top-down map) or the .ply in CloudCompare/Open3D"

test: $(STAMP) syslibs pcltools
	$(PY) -m pytest -q

# the largest simulated survey bench/survey.py scores end to end (1e6, 1e7 or 1e8 points; the
# 1e8 set takes about 15 minutes and 12 GB of disk in bench/data, made once and kept)
SURVEY_POINTS ?= 1e8
bench: $(STAMP) syslibs
	$(PY) -m pip install --quiet -e '.[bench]'
	$(PY) bench/accuracy.py --out bench/accuracy.json
	$(PY) bench/run.py --out bench/results.json
	$(PY) bench/sequence.py --out bench/sequence.json
	$(PY) bench/compile_times.py --out bench/compile_times.json
	$(PY) bench/freespace.py --out bench/freespace.json
	$(PY) bench/scored_bag.py --out bench/scored_bag.json
	$(PY) bench/survey.py --out bench/survey.json --max-points $(SURVEY_POINTS)

# Coverage-guided fuzzing of every loader (atheris, libFuzzer) for FUZZ_SECONDS; findings are
# saved as fuzz/findings/crash-* (inputs that raise anything but a one-line InputError).
FUZZ_SECONDS ?= 300
fuzz: $(STAMP) syslibs
	$(PY) -m pip install --quiet atheris
	@mkdir -p fuzz/corpus_dir fuzz/findings
	$(PY) fuzz/fuzz_loaders.py fuzz/corpus_dir -max_total_time=$(FUZZ_SECONDS) -timeout=20 \
	  -rss_limit_mb=4096 -artifact_prefix=fuzz/findings/ -print_final_stats=1

lint: $(STAMP)
	$(VENV)/bin/ruff check tt3d tests bench data docs fuzz

clean:
	rm -rf out .pytest_cache .hypothesis
