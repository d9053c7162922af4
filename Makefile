# The two commands of the README: `make demo` and `make test`. Each sets up .venv itself.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo envs test lint docs bench reproduce reproduce-check clean

# pip compiles the installed modules one by one; compileall does it on both cores (a fresh
# set-up in about 50 s instead of 75 s here). The compiled files matter where
# PYTHONDONTWRITEBYTECODE is set: without them every worker process compiles torch again when it
# imports it. A few of torch's files are not Python 3.11 and fail to compile; pip passes over
# them too, hence the `|| true`. The packages' own test folders (a fifth of the files) are left
# out: nothing here imports them.
PIP_INSTALL := $(BIN)/python -m pip install --quiet --no-compile -c constraints.txt
COMPILE := $(BIN)/python -m compileall -q -j 0 -x '/tests?/' $(VENV)/lib > /dev/null || true

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(PIP_INSTALL) -e '.[test,docs]'
	$(COMPILE)
	$(BIN)/python -c 'from ge_agents import fused; fused.main()'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/ge-eval run demo-chain-n100 --out results --jobs 2
	$(BIN)/ge-eval plot results/demo-chain-n100
	$(BIN)/ge-eval report results/demo-chain-n100
	@echo "figure: results/demo-chain-n100/curves.png (and .pdf)"

envs: $(STAMP)
	$(BIN)/python -m ge_envs.demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/cffconvert --validate -i CITATION.cff

# Two workers, one per core, each test file on one worker (its module fixtures computed once),
# handed out in collection order (tests/conftest.py puts the longest files first; by default
# xdist would order files by their number of tests, leaving one-test trainings for the end);
# then, in one process, the tests marked pool, which start worker processes of their own. pytest
# exits 5 when it selects no test: an error in either run, as the pool run always has some.
test: lint docs
	SDL_VIDEODRIVER=dummy $(BIN)/python -m pytest -n 2 --dist loadfile --no-loadscope-reorder \
	  -m "not pool"
	SDL_VIDEODRIVER=dummy $(BIN)/python -m pytest -p no:xdist -m pool || { status=$$?; \
	  test $$status -ne 5 || echo "make test: no test is marked pool; the pool run needs some" >&2; \
	  exit $$status; }

# The documentation site (docs/, mkdocs.yml) with the API reference from the docstrings, into
# site/. --strict: a broken link or cross-reference, or a docstring naming an argument the
# signature lacks, fails the build. No --quiet: it hides the warnings from --strict too, and a
# broken reference then passes.
docs: $(STAMP)
	$(BIN)/mkdocs build --strict

bench: $(STAMP)
	$(PIP_INSTALL) -e '.[bench]'
	$(BIN)/python bench/envs.py
	$(BIN)/python bench/agents.py

# REPRODUCTION.md: reproduce reruns every protocol it reports and the bandit study (about 24
# hours of 2 cores; its sections' cost lines give each) into results/, writes their reference
# files into the package and recomputes the report's tables and figures; reproduce-check only
# recomputes them from the shipped files.
# the protocols REPRODUCTION.md reports
REPRODUCED := fig2a-chain-n10 fig2b-chain-n50 fig2c-chain-n100 fig2d-visits-n128 \
  categorical-chain-n10 categorical-chain-n50 categorical-chain-n100 \
  fig5-ge-hparams-sparse-cartpole fig3a-sparse-cartpole fig3a-tuned-sparse-cartpole \
  fig3b-sparse-mountaincar fig3b-tuned-sparse-mountaincar \
  fig3c-sparse-acrobot fig3c-tuned-sparse-acrobot fig3d-mountaincar-visits \
  ge-needs-sparse-mountaincar ge-needs-sparse-acrobot ge-needs-sparse-cartpole \
  ge-hidden-prior-sparse-acrobot \
  fig4a-invertedpendulum fig4b-inverteddoublependulum fig4c-sparse-invertedpendulum \
  fig4d-sparse-inverteddoublependulum

reproduce: $(STAMP)
	$(BIN)/ge-eval run $(REPRODUCED) --out results --jobs 2
	for p in $(REPRODUCED); do $(BIN)/ge-eval reference results/$$p --out eval_protocols/reference || exit 1; done
	$(BIN)/python -m eval_protocols.bandit
	$(BIN)/ge-eval reproduction REPRODUCTION.md --write

reproduce-check: $(STAMP)
	$(BIN)/ge-eval reproduction REPRODUCTION.md

clean:
	rm -rf $(VENV) build *.egg-info
