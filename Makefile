# gaitwise: `make run` and `make test` work on a fresh clone (they create .venv first).
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: install run test bench lint report browser clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# The console's end-to-end tests drive Debian's chromium (Playwright's own download cannot
# work here); install it once if it is missing.
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  echo "installing Debian chromium for the browser tests"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null; }

run: $(STAMP)
	$(BIN)/gaitwise serve

# Two workers: half of the suite waits (real-time simulator, servers, subprocesses), and on a
# shared machine two processes get twice the CPU share of one. The browser tests share one
# Chromium, so they form one group on one worker (tests/e2e/conftest.py).
test: $(STAMP) browser
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup

bench: $(STAMP)
	$(BIN)/python -m bench

# The console's ES modules are checked by tsc (typescript from the npm registry, pinned in
# package-lock.json) against console/js/wire.d.ts, generated from the wire schemas.
lint: $(STAMP)
	$(BIN)/ruff check pipeline backend tests bench console/tools
	$(BIN)/mypy
	$(BIN)/lint-imports
	$(BIN)/python console/tools/gen_types.py --check
	@test -d node_modules || npm ci --silent
	npx tsc -p console

report: $(STAMP)
	$(BIN)/gaitwise report

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
