# primal fleet: `make demo`, `make test`. Everything runs in .venv (scripts/setup.sh).
SHELL := /bin/bash
.DEFAULT_GOAL := help
# Extra pytest arguments, e.g. make test PYTEST_ARGS="-k interfaces -x"
PYTEST_ARGS ?=

.PHONY: help setup test demo clean distclean

help:
	@echo "make setup      create .venv, install the pinned requirements, colcon build ros_ws (incremental)"
	@echo "make test       setup, then pytest tests/ (PYTEST_ARGS=\"...\" passes arguments on)"
	@echo "make demo       setup, then scripts/demo.sh"
	@echo "make clean      remove ros_ws/build, ros_ws/install, ros_ws/log (keeps .venv)"
	@echo "make distclean  clean, and remove .venv"
	@echo "By hand: scripts/setup.sh, then 'source scripts/env.sh' in your shell."

setup:
	@scripts/setup.sh

# pytest exits 5 when it collected no tests: a broken suite, so a failure, said out loud.
test: setup
	@source scripts/env.sh || exit 1; rc=0; python -m pytest tests/ $(PYTEST_ARGS) || rc=$$?; \
	if [[ $$rc -eq 5 ]]; then echo "make test: FAILED: pytest collected no tests (exit 5)" >&2; fi; \
	exit $$rc

demo: setup
	@source scripts/env.sh || exit 1; scripts/demo.sh

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log

distclean: clean
	rm -rf .venv
