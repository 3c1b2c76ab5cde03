# Two commands that work on a fresh machine: `make demo` and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test demo bench bench-full experiment clean

$(STAMP): pyproject.toml tests/requirements-mavproxy.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	@command -v gcc >/dev/null 2>&1 || { echo "installing gcc and python3-dev (NetfilterQueue, in .[test], builds from source)"; \
	  (apt-get update -qq && apt-get install -y -qq gcc python3-dev) >/dev/null || echo "warning: could not install gcc"; }
	@command -v iptables >/dev/null 2>&1 && test -e /usr/include/libnetfilter_queue/libnetfilter_queue.h || { \
	  echo "installing iptables and libnetfilter-queue-dev (the network-namespace field-link tests and bench)"; \
	  (apt-get update -qq && apt-get install -y -qq iptables iproute2 libnetfilter-queue-dev) >/dev/null \
	  || echo "warning: could not install iptables/libnetfilter-queue-dev"; }
	$(BIN)/python -m pip install -q -e '.[gcs,sim,test]'  # every extra: the vehicle's core, the GCS, the simulator, the tests
	$(BIN)/python -m pip install -q --no-deps -r tests/requirements-mavproxy.txt  # a real GCS for the sitl tests
	@command -v spin >/dev/null 2>&1 || { echo "installing the SPIN model checker (Debian package spin)"; \
	  (apt-get update -qq && apt-get install -y -qq spin) >/dev/null || echo "warning: could not install spin"; }
	@command -v gcc >/dev/null 2>&1 || { echo "installing gcc (SPIN preprocesses with it and compiles its verifier)"; \
	  (apt-get update -qq && apt-get install -y -qq gcc) >/dev/null || echo "warning: could not install gcc"; }
	@{ command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; } || { echo "installing Debian's chromium and chromium-driver (the gcs serve browser test)"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver) >/dev/null || echo "warning: could not install chromium"; }
	touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q

demo: $(STAMP)
	$(BIN)/python -m sitl.fleet.demo

bench: $(STAMP)  # every bench in its quick form, under 10 minutes on 2 cores (bench/run_all.py QUICK)
	$(BIN)/python bench/run_all.py

bench-full: $(STAMP)  # every bench at its default size (about 40 minutes)
	$(BIN)/python bench/run_all.py --full

experiment: $(STAMP)
	$(BIN)/sitl experiment paper-5.3 --runs 150

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache out
