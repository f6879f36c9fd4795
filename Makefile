# mintex — every target uses .venv (created and installed on first use).
PY      := .venv/bin/python
STAMP   := .venv/.installed
TRIALS  ?= 50
export PYTHONUNBUFFERED := 1

.PHONY: install test lint benchmark benchmark-static benchmark-tv benchmark-paper smoke \
        bench-classical bench-pinn bench-conditioned clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	# torch is pinned to the CPU wheel (2.13.0) in pyproject.toml; GPU users: see README.
	$(PY) -m pip install -q -e '.[dev,dask]'
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	$(PY) -m ruff check mintex baselines tests benchmarks

# The main job: static + time-varying paper-field benchmarks (fast preset, all solvers) and reports.
benchmark: benchmark-static benchmark-tv

benchmark-static: $(STAMP)
	$(PY) -m mintex.compare --field paper-static --trials $(TRIALS) --preset fast --out runs/paper-static --resume
	$(PY) -m mintex.report runs/paper-static

benchmark-tv: $(STAMP)
	$(PY) -m mintex.compare --field paper-time-varying --trials $(TRIALS) --preset fast --out runs/paper-time-varying --resume
	$(PY) -m mintex.report runs/paper-time-varying

benchmark-paper: $(STAMP)
	$(PY) -m mintex.compare --field paper-static --trials $(TRIALS) --preset paper --out runs/paper-static-paperpreset --resume
	$(PY) -m mintex.report runs/paper-static-paperpreset

smoke: $(STAMP)
	$(PY) -m mintex.compare --field paper-static --trials 3 --preset smoke --out runs/smoke
	$(PY) -m mintex.report runs/smoke

# Per-solver benchmarks whose printed figures are quoted in the README.
bench-classical: $(STAMP)
	$(PY) benchmarks/classical.py --trials $(TRIALS)

bench-pinn: $(STAMP)
	$(PY) benchmarks/pinn.py --trials 20

bench-conditioned: $(STAMP)
	$(PY) benchmarks/conditioned.py --trials $(TRIALS)

clean:
	rm -rf .pytest_cache .ruff_cache reports/smoke runs/smoke
