# mintex — every target uses .venv (created and installed on first use).
PY      := .venv/bin/python
STAMP   := .venv/.installed
TRIALS  ?= 50
export PYTHONUNBUFFERED := 1

.PHONY: install test lint benchmark benchmark-static benchmark-tv benchmark-box benchmark-box-static benchmark-box-tv benchmark-x0 benchmark-paper benchmark-paper-readings benchmark-published benchmark-published-screen benchmark-drift benchmark-repeats bench-evaluate \
        reports smoke bench-classical bench-conditioned bench-invariance bench-grid-cost benchmark-pinn benchmark-pinn-static benchmark-pinn-tv \
        benchmark-pinn-nobox benchmark-pinn-nobox-static benchmark-pinn-nobox-tv clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	# torch is pinned to the CPU wheel (2.13.0) in pyproject.toml; GPU users: see docs/benchmark.md.
	$(PY) -m pip install -q -e '.[dev,dask]'
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	$(PY) -m ruff check mintex baselines tests benchmarks examples

# The main job: static + time-varying paper-field benchmarks (fast preset) and their reports, on the
# paper's formulation (no state constraint: the workspace only frames the pairs). Resumable. The same
# solvers on the box-constrained problem: make benchmark-box. Every available solver (ponn included)
# except pinn-x0 and nn-x0 (they train once per goal: see benchmark-x0) and the per-pair networks
# neural-direct and pinn-shooting (~40 s each per pair would take the run past an hour: see
# benchmark-pinn, which measures them on the same pairs).
BENCH_EXCLUDE := pinn-x0,nn-x0,neural-direct,pinn-shooting
# Two local workers (rows marked parallel); WORKERS=1 for serial timings.
WORKERS ?= 2
TIMEOUT ?= 300
COMPARE := $(PY) -m mintex.compare --trials $(TRIALS) --workers $(WORKERS) --timeout $(TIMEOUT) --resume
benchmark: benchmark-static benchmark-tv

benchmark-static: $(STAMP)
	$(COMPARE) --field paper-static --preset fast --exclude $(BENCH_EXCLUDE) --box-constraint false \
		--out runs/paper-static-nobox
	$(PY) -m mintex.report runs/paper-static-nobox

benchmark-tv: $(STAMP)
	$(COMPARE) --field paper-time-varying --preset fast --exclude $(BENCH_EXCLUDE) --box-constraint false \
		--out runs/paper-time-varying-nobox
	$(PY) -m mintex.report runs/paper-time-varying-nobox

# The box-constrained problem (paths must stay in the workspace; the best path often rides a wall):
# the same solvers and pairs; its reports add Tables II/III over the trials whose optimum is interior.
benchmark-box: benchmark-box-static benchmark-box-tv

benchmark-box-static: $(STAMP)
	$(COMPARE) --field paper-static --preset fast --exclude $(BENCH_EXCLUDE) --box-constraint true \
		--out runs/paper-static
	$(PY) -m mintex.report runs/paper-static

benchmark-box-tv: $(STAMP)
	$(COMPARE) --field paper-time-varying --preset fast --exclude $(BENCH_EXCLUDE) --box-constraint true \
		--out runs/paper-time-varying
	$(PY) -m mintex.report runs/paper-time-varying

# Fixed goal: pinn-x0 and nn-x0 train once and answer every start.
benchmark-x0: $(STAMP)
	$(COMPARE) --field paper-static --preset fast --goal 10 8 --out runs/paper-static-goal
	$(PY) -m mintex.report runs/paper-static-goal

# The seed paper's recipe (pinn --preset paper, annealing on) on the first 10 make-benchmark pairs
# of each paper field, and without annealing on 5 static ones, on the paper's formulation (no box
# constraint); reference gives delta. Hours.
PAPER_TIMEOUT ?= 3600
COMPARE_PAPER := $(PY) -m mintex.compare --workers $(WORKERS) --timeout $(PAPER_TIMEOUT) --resume \
	--preset paper --solvers pinn,reference --box-constraint false
benchmark-paper: $(STAMP)
	$(COMPARE_PAPER) --trials 10 --field paper-static --out runs/paper-anneal-static-nobox
	$(PY) -m mintex.report runs/paper-anneal-static-nobox
	$(COMPARE_PAPER) --trials 10 --field paper-time-varying --out runs/paper-anneal-time-varying-nobox
	$(PY) -m mintex.report runs/paper-anneal-time-varying-nobox
	$(COMPARE_PAPER) --trials 5 --field paper-static --option pinn.anneal=false --out runs/paper-noanneal-static-nobox
	$(PY) -m mintex.report runs/paper-noanneal-static-nobox

# The paper's recipe read every way its text allows: a fractional-factorial screen of pinn --preset paper
# (the readings: benchmarks/paper_readings.py, docs/pinn.md) with reference, READINGS_TRIALS pairs per
# paper field, the paper's formulation (no box constraint), 10,000 epochs; one resumable run folder per
# reading and field under runs/readings, then runs/readings/summary.md (beside Tables II/III). About 6 CPU
# hours (3 h at two workers); interrupt and rerun to continue, the summary shows what is finished.
READINGS_TRIALS ?= 5
benchmark-paper-readings: $(STAMP)
	$(PY) benchmarks/paper_readings.py run --trials $(READINGS_TRIALS) --workers $(WORKERS) \
		--timeout $(PAPER_TIMEOUT) --out runs/readings
	$(PY) benchmarks/paper_readings.py summary --out runs/readings

# The authors' published pair (their PINN's CSV, tests/data/published): pinn --preset paper, or READING=<name>
# of benchmarks/published.py, beside the CSV's J, tf, L1-L9 and the best known cost (~5 CPU min).
READING ?=
benchmark-published: $(STAMP)
	$(PY) benchmarks/published.py solve $(if $(READING),--reading $(READING)) --out runs/published

# The second readings screen on that pair (23 readings at 10,000 epochs, ~2 CPU hours; resumable), then
# its table (runs/published/summary.md).
benchmark-published-screen: $(STAMP)
	$(PY) benchmarks/published.py screen --workers $(WORKERS) --out runs/published

# The follow-up's moving threat (drift-9: 9 drifting peaks, v = 3, lam = 0, no box) from its 48 starts to (0, 0),
# beside the authors' published shooting runs (benchmarks/data/drift9): six solvers, about 2 CPU hours
# (pinn and pinn-shooting take ~55 s a start); resumable. The report: runs/drift-9/drift9/drift9.md.
DRIFT_SOLVERS := reference,collocation,ponn,shooting-scipy,pinn,pinn-shooting
benchmark-drift: $(STAMP)
	$(PY) -m mintex.compare --field drift-9 --pairs drift-9 --solvers $(DRIFT_SOLVERS) --workers $(WORKERS) \
		--timeout 900 --resume --out runs/drift-9
	$(PY) benchmarks/drift.py report runs/drift-9

# 3 trials, smoke preset, all solvers, then the report (replaced on every run). The goal is
# fixed so that pinn-x0 and nn-x0 train once instead of once per trial; Gekko (no smoke preset) gets one guess.
smoke: $(STAMP)
	rm -rf runs/smoke reports/smoke
	$(PY) -m mintex.compare --field paper-static --trials 3 --preset smoke --goal 10 8 --timeout $(TIMEOUT) \
		--option shooting-gekko.guesses=1 --option shooting-gekko.fallback=0 \
		--option shooting-gekko.per_guess_time=10 --out runs/smoke
	$(PY) -m mintex.report runs/smoke

# The classical solvers, each preset a labelled variant, on the paper-static pairs, serial (their
# timings do not disturb each other), then the report. benchmarks/classical.py stays for what rows do
# not hold: collocation's mesh check (--option collocation.mesh_check=true) and its printed summary.
CLASSICAL := collocation:default,collocation:fast,shooting-scipy,shooting-gekko,reference
bench-classical: $(STAMP)
	$(PY) -m mintex.compare --field paper-static --trials $(TRIALS) --solvers $(CLASSICAL) --timeout 120 \
		--resume --out runs/classical-static
	$(PY) -m mintex.report runs/classical-static

# Seed spread: REPEATS seeds of every stochastic solver (the per-pair networks on the seeded pairs; the
# conditioned ones with the goal fixed, so that each repeat trains one model) on REPEAT_TRIALS pairs per
# paper field, reference giving delta; deterministic solvers run once. Hours; resumable.
REPEATS ?= 3
REPEAT_TRIALS ?= 20
REPEAT_PRESET ?= fast
REPEAT_PER_PAIR := pinn,pinn-shooting,neural-direct,reference
REPEAT_CONDITIONED := pinn-x0,pinn-pair,nn-x0,nn-pair,reference
COMPARE_REPEATS := $(PY) -m mintex.compare --trials $(REPEAT_TRIALS) --repeats $(REPEATS) --preset $(REPEAT_PRESET) \
	--workers $(WORKERS) --timeout $(TIMEOUT) --resume
benchmark-repeats: $(STAMP)
	$(COMPARE_REPEATS) --field paper-static --solvers $(REPEAT_PER_PAIR) --out runs/repeats-static
	$(PY) -m mintex.report runs/repeats-static
	$(COMPARE_REPEATS) --field paper-time-varying --solvers $(REPEAT_PER_PAIR) --out runs/repeats-time-varying
	$(PY) -m mintex.report runs/repeats-time-varying
	$(COMPARE_REPEATS) --field paper-static --goal 10 8 --solvers $(REPEAT_CONDITIONED) \
		--out runs/repeats-conditioned-static
	$(PY) -m mintex.report runs/repeats-conditioned-static
	$(COMPARE_REPEATS) --field paper-time-varying --goal 10 8 --solvers $(REPEAT_CONDITIONED) \
		--out runs/repeats-conditioned-time-varying
	$(PY) -m mintex.report runs/repeats-conditioned-time-varying

# The per-pair networks side by side on the make-benchmark pairs: the fast PINN, neural-direct
# (not a PINN), the PINN -> shooting hybrid, shooting from its own guesses, and reference (~1.7 h at
# two workers); then the same LM shooting from the flat-field straight-line guess (a few minutes).
PINN_SOLVERS := pinn,neural-direct,pinn-shooting,shooting-scipy,reference
benchmark-pinn: benchmark-pinn-static benchmark-pinn-tv

benchmark-pinn-static: $(STAMP)
	$(COMPARE) --field paper-static --preset fast --solvers $(PINN_SOLVERS) --out runs/pinn-static
	$(PY) -m mintex.report runs/pinn-static
	$(COMPARE) --field paper-static --solvers pinn-shooting,reference --option pinn-shooting.guess=line \
		--out runs/line-shooting-paper-static
	$(PY) -m mintex.report runs/line-shooting-paper-static

benchmark-pinn-tv: $(STAMP)
	$(COMPARE) --field paper-time-varying --preset fast --solvers $(PINN_SOLVERS) --out runs/pinn-time-varying
	$(PY) -m mintex.report runs/pinn-time-varying
	$(COMPARE) --field paper-time-varying --solvers pinn-shooting,reference --option pinn-shooting.guess=line \
		--out runs/line-shooting-paper-time-varying
	$(PY) -m mintex.report runs/line-shooting-paper-time-varying

# The fast PINN and its hybrid on the paper's formulation (no state constraint), beside shooting-scipy
# and reference on the make-benchmark pairs (about 80 CPU min per field).
PINN_NOBOX_SOLVERS := pinn,pinn-shooting,shooting-scipy,reference
benchmark-pinn-nobox: benchmark-pinn-nobox-static benchmark-pinn-nobox-tv

benchmark-pinn-nobox-static: $(STAMP)
	$(COMPARE) --field paper-static --preset fast --solvers $(PINN_NOBOX_SOLVERS) --box-constraint false \
		--out runs/pinn-static-nobox
	$(PY) -m mintex.report runs/pinn-static-nobox

benchmark-pinn-nobox-tv: $(STAMP)
	$(COMPARE) --field paper-time-varying --preset fast --solvers $(PINN_NOBOX_SOLVERS) --box-constraint false \
		--out runs/pinn-time-varying-nobox
	$(PY) -m mintex.report runs/pinn-time-varying-nobox

bench-conditioned: $(STAMP)
	$(PY) benchmarks/conditioned.py --trials $(TRIALS)

# Units, quarter turns, mirror images, reversal and the lam/c shift (mintex.scaling) on more cases than
# make test: the classical solvers should agree within 1e-6 (rows beyond it are marked !); the spread of
# shooting-gekko, nn-pair and pinn-pair is reported. CASES random compositions per field on top of the
# named ones. A few hours: gekko and the networks rebuild or retrain for every transformed problem (the
# classical solvers alone take minutes: benchmarks/invariance.py --solvers collocation,reference,shooting-scipy).
CASES ?= 2
# What scoring costs: evaluate CPU per answer (median, p90) per field and solver, and the harness's
# overhead per row (compare --workers 1). TREE=<another checkout> scores the same answers with its evaluator.
bench-evaluate: $(STAMP)
	$(PY) benchmarks/evaluate_speed.py $(if $(TREE),--tree $(TREE))

bench-invariance: $(STAMP)
	$(PY) benchmarks/invariance.py --cases $(CASES) --fields paper-static,paper-time-varying,random:1

# The cost of a gridded field against the peak sum it samples (numpy, torch, CasADi, a PINN step): seconds.
bench-grid-cost: $(STAMP)
	$(PY) benchmarks/grid_cost.py

# Every report, figures included, re-made from the run folders under runs/ (rows and stored trajectories). The
# docs keep a report's tables and rows only (docs/results/<date>/); their figures come back this way.
reports: $(STAMP)
	@for d in runs/*/; do test -f $$d/results.jsonl && $(PY) -m mintex.report $$d || true; done

clean:
	rm -rf .pytest_cache .ruff_cache reports/smoke runs/smoke
