# Two entry points, each doing all of its own set-up on a fresh machine:
#   make demo   - the paper reproduction into results/, the spatial one into results/ipanema2/
#   make test   - cargo test + pytest
# .venv is created when missing and refreshed when pyproject.toml or the Rust
# sources change, so a warm machine stays quick.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# The reproduction needs only the core dependencies (no torch): its own stamp.
BASE_STAMP := $(VENV)/.installed-base
RUST_SRC := $(shell find src -name '*.rs') Cargo.toml $(wildcard Cargo.lock) $(wildcard cdpr_env/robots/*.toml)

.PHONY: demo test test-rust test-python lint bench dist clean

demo: $(BASE_STAMP)
	$(VENV)/bin/cdpr-sim reproduce --out results
	$(VENV)/bin/cdpr-sim reproduce --robot ipanema2 --out results/ipanema2

test: test-rust test-python

test-rust:
	cargo test --release

test-python: $(STAMP)
	$(PY) -m pytest -q

# The fuzz targets are a crate of their own, which cargo test never builds:
# checked here so that they keep compiling against the core.
lint:
	cargo fmt --check
	cargo clippy --release --all-targets -- -D warnings
	cargo clippy --release --features python -- -D warnings
	cd fuzz && cargo check --bins

bench: $(BASE_STAMP)
	$(VENV)/bin/cdpr-sim bench

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip

# Editable install: the built extension lands beside cdpr_env/ (release build).
# The extension is abi3 (cdpr_env/_core.abi3.so); a version-specific one left
# by an older build would be imported before it, so it goes first.
$(STAMP): pyproject.toml $(RUST_SRC) | $(PY)
	rm -f cdpr_env/_core.cpython-*.so
	$(PY) -m pip install -e ".[test,train]"
	touch $@ $(BASE_STAMP)

$(BASE_STAMP): pyproject.toml $(RUST_SRC) | $(PY)
	rm -f cdpr_env/_core.cpython-*.so
	$(PY) -m pip install -e .
	touch $@

# The abi3 wheel and the sdist into dist/ (maturin installed into .venv for the sdist).
dist: $(BASE_STAMP)
	$(PY) -m pip wheel . --no-deps -q -w dist
	$(PY) -m pip install -q "maturin>=1.16,<2"
	$(VENV)/bin/maturin sdist -o dist

clean:
	rm -rf $(VENV) target results cdpr_env/_core*.so
