# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
# Both create or reuse .venv; the install step reruns only when pyproject.toml or
# constraints.txt changed (the stamp file records that).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test lint format bench clean estimators system-deps system-deps-firmware \
	system-deps-flash firmware harness flash

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[dev]'
	touch $(STAMP)

# Debian packages the tests drive for real (a compiler, a simulator, a database, a browser),
# listed by group in system-packages.txt; each target installs only its own groups, and only
# the packages missing (root, or sudo). $(call packages,GROUP ...): the names in those groups.
packages = $(shell awk -v want=" $(1) " '/^\[/ { group = substr($$1, 2, length($$1) - 2); next } \
	/^[a-z0-9]/ && index(want, " " group " ") { print $$1 }' system-packages.txt)
ALL_GROUPS := $(shell sed -n 's/^\[\(.*\)\]$$/\1/p' system-packages.txt)

# $(call install-missing,PACKAGE ...)
define install-missing
	@missing=$$(for p in $(1); do dpkg -s "$$p" >/dev/null 2>&1 || echo "$$p"; done); \
	if [ -n "$$missing" ]; then \
		echo "installing Debian packages:" $$missing; \
		SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
		$$SUDO apt-get update -q >/dev/null && \
		DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q --no-install-recommends $$missing >/dev/null; \
	fi
endef

system-deps:
	$(call install-missing,$(call packages,$(ALL_GROUPS)))

system-deps-firmware:
	$(call install-missing,$(call packages,firmware))

system-deps-flash:
	$(call install-missing,$(call packages,firmware flash))

# The rig's reference firmware (docs/firmware.md): firmware/build/tentacle-rig.elf and .hex,
# the libsimavr co-simulation harness beside it, and flashing an Arduino Uno / Nano.
firmware: system-deps-firmware
	$(MAKE) -C firmware all

harness: system-deps-firmware
	$(MAKE) -C firmware harness

PORT ?= /dev/ttyACM0
flash: system-deps-flash firmware
	$(MAKE) -C firmware flash PORT=$(PORT)

# The suite in 3 workers on 2 cores (pytest-xdist): many tests wait on a rig's real time,
# so their waits overlap (a fresh clone, CI=true: 791 s with -n 3, 1014 s with -n 2).
# TEST_WORKERS=0 runs it in one process. worksteal evens out the long end-to-end tests;
# the 25 slowest are printed so a CI log shows where the time goes.
TEST_WORKERS ?= 3
test: $(STAMP) system-deps firmware harness
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal --durations=25

demo: $(STAMP)
	$(PY) -m orchestrator demo

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m mypy

format: $(STAMP)
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

# Rebuild the shipped frozen estimators from seeded twin data (docs/estimator.md).
estimators: $(STAMP)
	for m in dragonskin ecoflex; do for k in affine polynomial; do \
		$(PY) -m orchestrator estimator reproduce --material $$m --model $$k || exit 1; \
	done; done

bench: $(STAMP)
	$(PY) -m benchmarks

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
