# The README's two commands: `make reproduce` (regenerate every figure) and `make test` (all the tests).
# Both create .venv from environment.lock first when it is missing or older than the lock.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
PROFILE ?= default
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: reproduce book test unit notebooks nbval lint venv clean lock lab hooks refresh restore

$(STAMP): environment.lock pyproject.toml
	@# the base interpreter, even when $(PYTHON) is this venv's own (make run from an activated venv)
	base="$$($(PYTHON) -c 'import sys; print(sys._base_executable)')" && rm -rf $(VENV) && "$$base" -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r environment.lock
	$(BIN)/python -m pip install --quiet --no-deps -e .
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 > /dev/null
	@$(MAKE) --no-print-directory hooks
	touch $(STAMP)

venv: $(STAMP)

# git's clean filter for the notebooks (.gitattributes) lives in .git/config, which no clone carries, so the
# targets that run notebooks install it; a no-op when it is there already or outside a git checkout.
NBSTRIP := $(BIN)/python -I aifpaper/plumbing/nbstrip.py
hooks:
	@if git rev-parse --git-dir > /dev/null 2>&1 && [ "$$(git config --get filter.nbstrip.clean)" != "$(NBSTRIP)" ]; \
	then git config filter.nbstrip.clean "$(NBSTRIP)" && echo "git: notebooks are stored stripped (filter.nbstrip)"; fi
	@# a notebook the filter cannot parse is refused, never stored unstripped
	@if git rev-parse --git-dir > /dev/null 2>&1 && [ "$$(git config --get filter.nbstrip.required)" != "true" ]; \
	then git config filter.nbstrip.required true; fi
	@# a required filter needs its smudge side too, or every checkout of a notebook fails (and leaves it deleted)
	@if git rev-parse --git-dir > /dev/null 2>&1 && [ "$$(git config --get filter.nbstrip.smudge)" != "cat" ]; \
	then git config filter.nbstrip.smudge cat; fi

# a notebook run in place outside the lab (nbclient, papermill, nbconvert --inplace) is listed by `git status`
# with an empty diff: let git record again those whose stripped form it holds (stages nothing)
refresh: hooks
	@$(NBSTRIP) --refresh notebooks/*.ipynb

# after a save in the lab git holds a notebook as unchanged, so `git checkout` keeps its outputs: write the
# committed form back, `make restore NB=notebooks/03_focus.ipynb`
restore: hooks
	@if [ -z "$(NB)" ]; then echo "make restore NB=notebooks/NN_name.ipynb [...]: which notebooks" >&2; exit 2; fi
	@$(NBSTRIP) --restore $(NB)

lab: $(STAMP) hooks
	env $$($(BIN)/python -c "import aifpaper; print(aifpaper.numerics.shell())") AIFPAPER_PROFILE=$(PROFILE) $(BIN)/jupyter lab --notebook-dir=notebooks \
	  $$([ "$$(id -u)" = 0 ] && echo --allow-root) --FileContentsManager.post_save_hook=aifpaper.plumbing.nbstrip.post_save

reproduce: $(STAMP)
	$(BIN)/aifpaper reproduce --profile $(PROFILE)
	$(BIN)/aifpaper book --profile $(PROFILE)

book: $(STAMP)
	$(BIN)/aifpaper book --profile $(PROFILE)

test: $(STAMP) hooks
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports --no-cache
	$(BIN)/pytest -q tests
	@# the same bits whatever ATen's capability dispatch (aifpaper pins AVX2; a user's setting wins)
	ATEN_CPU_CAPABILITY=avx2 $(BIN)/pytest -q -p no:cacheprovider tests/test_batch_invariance.py tests/test_golden.py
	ATEN_CPU_CAPABILITY=default $(BIN)/pytest -q -p no:cacheprovider tests/test_batch_invariance.py tests/test_golden.py
	$(BIN)/aifpaper reproduce --profile smoke
	$(BIN)/aifpaper book --profile smoke --out build/book-smoke
	AIFPAPER_BOOK=build/book-smoke $(BIN)/pytest -q -p no:cacheprovider tests/test_book.py -k real_book
	AIFPAPER_PROFILE=smoke $(BIN)/pytest -q -p no:cacheprovider --nbval-lax notebooks

lock:
	rm -rf build/lockenv && $(PYTHON) -m venv build/lockenv
	build/lockenv/bin/python -m pip install --quiet torch==2.13.0
	@# every extra, so that the lock pins all of them (tests/test_packaging.py checks this list)
	build/lockenv/bin/python -m pip install --quiet -e '.[notebooks,book,dask,dev]'
	( echo "# aifpaper locked environment: every package pinned (pip format)."; \
	  echo "# Regenerate: make lock (see README.md, 'The locked environment')."; \
	  build/lockenv/bin/python -m pip freeze --exclude-editable | grep -v '^aifpaper' \
	  | sed -E 's/^torch==([0-9.]+)\+cpu/torch==\1/' ) > environment.lock

clean:
	rm -rf build .setuptools-build
