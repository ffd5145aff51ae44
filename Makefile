# mien — the two commands a new user runs: `make run` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint typecheck pytest nodetest sheet bench clean

# npm ci: the browser's face tracker (@vladmandic/human and its models), served at /vendor/
$(STAMP): pyproject.toml package-lock.json
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	npm ci --no-audit --no-fund
	touch $(STAMP)

# Serve the demo on the embedded defaults: a room "demo" with avatars made from the
# sample portraits and synthetic faces, at http://127.0.0.1:8000 (data in ./var).
run: $(STAMP)
	$(BIN)/mien demo $(if $(PORT),--port $(PORT))

test: $(STAMP) lint typecheck pytest nodetest

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

# three workers: the suite mostly waits on real servers and sockets (tests/conftest.py);
# then the tests that time frames and rates, alone, each failure run once more (a clean-clone
# run saw three of them fail together, mid-phase, on a machine busy for a few seconds, and
# all pass when run again at once: a slow path fails both times)
PYTEST_WORKERS ?= 3
pytest: $(STAMP)
	$(BIN)/pytest -q -n $(PYTEST_WORKERS) --dist loadgroup -m 'not timing'
	$(BIN)/pytest -q -m timing --reruns 1

nodetest:
	@if [ -d client_web/test ]; then node --test client_web/test/; else echo "no client_web tests yet"; fi

sheet: $(STAMP)
	$(BIN)/python -m mien_face.demo --docs

bench: $(STAMP)
	$(BIN)/python bench/engine_bench.py
	$(BIN)/python bench/render_bench.py

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache
