# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
# Both create or reuse .venv; the install step reruns only when pyproject.toml or
# constraints.txt changed (the stamp file records that).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test lint format bench clean estimators system-deps firmware harness flash

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[dev]'
	touch $(STAMP)

# Debian packages the tests drive for real (a compiler, a simulator, a database, a browser):
# listed in system-packages.txt, installed here only when one is missing (root, or sudo).
system-deps:
	@missing=$$(grep -v '^#' system-packages.txt | xargs -r -n1 sh -c 'dpkg -s "$$0" >/dev/null 2>&1 || echo "$$0"'); \
	if [ -n "$$missing" ]; then \
		echo "installing Debian packages: $$missing"; \
		SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
		$$SUDO apt-get update -q >/dev/null && \
		DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q --no-install-recommends $$missing >/dev/null; \
	fi

# The rig's reference firmware (docs/firmware.md): firmware/build/tentacle-rig.elf and .hex,
# the libsimavr co-simulation harness beside it, and flashing an Arduino Uno / Nano.
firmware: system-deps
	$(MAKE) -C firmware all

harness: system-deps
	$(MAKE) -C firmware harness

PORT ?= /dev/ttyACM0
flash: firmware
	$(MAKE) -C firmware flash PORT=$(PORT)

test: $(STAMP) system-deps firmware harness
	$(PY) -m pytest -q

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
