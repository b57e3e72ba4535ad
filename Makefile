# One entry point for humans and CI. Every target sets up (or reuses) .venv first.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup run demo test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/system-deps scripts/precompile.py scripts/build_kernels.py
	bash scripts/system-deps
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	$(BIN)/python scripts/precompile.py
	touch $(STAMP)

run: $(STAMP)
	@echo "SRE service on http://127.0.0.1:8000 (API docs: /docs; Ctrl-C stops it). Try, in another shell:"
	@echo "  $(BIN)/python -m api.example_scan --format json --layers cost > /tmp/sre-scan.json"
	@echo "  curl -s -H 'Content-Type: application/json' -H 'Accept: application/json' --data-binary @/tmp/sre-scan.json http://127.0.0.1:8000/v1/analyze | head -c 400"
	$(BIN)/sre serve --host 127.0.0.1 --port 8000

demo: $(STAMP)
	$(BIN)/sre demo --out demo-output

test: $(STAMP)
	bash scripts/system-deps --browser
	$(BIN)/python scripts/precompile.py
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m tests.bench $(BENCH_ARGS)

clean:
	rm -rf $(VENV) build *.egg-info demo-output sre/_aot*.so sre/_aot_index.json

# Build the container image and prove it (docker/README.md); root, ~5 min, installs Debian packages.
.PHONY: container-test
container-test:
	bash docker/test
