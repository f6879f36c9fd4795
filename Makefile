# mintex — every target uses .venv (created and installed on first use).
PY      := .venv/bin/python
STAMP   := .venv/.installed
TRIALS  ?= 50
export PYTHONUNBUFFERED := 1

.PHONY: install test lint benchmark benchmark-static benchmark-tv benchmark-x0 benchmark-paper smoke \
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

# The main job: static + time-varying paper-field benchmarks (fast preset, all solvers but
# pinn-x0, which trains once per goal: see benchmark-x0) and their reports. Resumable.
# Two local workers (rows marked parallel); WORKERS=1 for serial timings.
WORKERS ?= 2
TIMEOUT ?= 300
COMPARE := $(PY) -m mintex.compare --trials $(TRIALS) --workers $(WORKERS) --timeout $(TIMEOUT) --resume
benchmark: benchmark-static benchmark-tv

benchmark-static: $(STAMP)
	$(COMPARE) --field paper-static --preset fast --exclude pinn-x0 --out runs/paper-static
	$(PY) -m mintex.report runs/paper-static

benchmark-tv: $(STAMP)
	$(COMPARE) --field paper-time-varying --preset fast --exclude pinn-x0 --out runs/paper-time-varying
	$(PY) -m mintex.report runs/paper-time-varying

# Fixed goal: pinn-x0 trains once and answers every start.
benchmark-x0: $(STAMP)
	$(COMPARE) --field paper-static --preset fast --goal 10 8 --out runs/paper-static-goal
	$(PY) -m mintex.report runs/paper-static-goal

PAPER_TIMEOUT ?= 3600
benchmark-paper: $(STAMP)
	$(COMPARE) --field paper-static --preset paper --timeout $(PAPER_TIMEOUT) --out runs/paper-static-paperpreset
	$(PY) -m mintex.report runs/paper-static-paperpreset

# 3 trials, smoke preset, all solvers, then the report (replaced on every run). The goal is
# fixed so that pinn-x0 trains once instead of once per trial; Gekko (no smoke preset) gets one guess.
smoke: $(STAMP)
	rm -rf runs/smoke reports/smoke
	$(PY) -m mintex.compare --field paper-static --trials 3 --preset smoke --goal 10 8 --timeout $(TIMEOUT) \
		--option shooting-gekko.guesses=1 --option shooting-gekko.fallback=0 \
		--option shooting-gekko.per_guess_time=10 --out runs/smoke
	$(PY) -m mintex.report runs/smoke

# Per-solver benchmarks whose printed figures are quoted in the README.
bench-classical: $(STAMP)
	$(PY) benchmarks/classical.py --trials $(TRIALS)

bench-pinn: $(STAMP)
	$(PY) benchmarks/pinn.py --trials 20 --field paper-static
	$(PY) benchmarks/pinn.py --trials 20 --field paper-time-varying

bench-conditioned: $(STAMP)
	$(PY) benchmarks/conditioned.py --trials $(TRIALS)

clean:
	rm -rf .pytest_cache .ruff_cache reports/smoke runs/smoke
