# probescan: `make demo` and `make test` work on a fresh clone; they create .venv from the lock file.
PYTHON_SYSTEM ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow lint bench lock clean firmware web browser

$(STAMP): requirements.lock pyproject.toml
	@$(PYTHON_SYSTEM) -c 'import sys; assert sys.version_info >= (3, 11), "probescan needs Python >= 3.11"'
	$(PYTHON_SYSTEM) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(STAMP)

demo: $(STAMP) web
	$(VENV)/bin/probescan demo

# The trigger firmware (firmware/): installs Debian's AVR toolchain and simavr's library when
# missing, builds both sketches for the ATmega328P (printing flash/RAM use), runs the logic's
# host unit tests and builds the simavr rig that tests/firmware runs. Only what the build
# uses, without apt's recommended packages: the compilers (g++ and gcc for the host tests and
# the rig; gcc-avr, which brings binutils-avr, and avr-libc), the Arduino core sources
# (arduino-core-avr; firmware/sketch.mk builds them, so neither arduino-mk nor the Java IDE it
# depends on) and libsimavr-dev (the rig links libsimavr; the simavr program is not used).
FIRMWARE_PACKAGES := g++ gcc gcc-avr avr-libc arduino-core-avr libsimavr-dev
ARDUINO_CORE := /usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

firmware:
	@if ! command -v avr-gcc >/dev/null || ! command -v g++ >/dev/null \
	    || [ ! -f $(ARDUINO_CORE) ] || [ ! -f /usr/include/simavr/sim_avr.h ]; then \
	  echo "installing the firmware toolchain: $(FIRMWARE_PACKAGES)"; \
	  $(SUDO) apt-get install -y --no-install-recommends $(FIRMWARE_PACKAGES) \
	    || { $(SUDO) apt-get update \
	         && $(SUDO) apt-get install -y --no-install-recommends $(FIRMWARE_PACKAGES); }; \
	fi
	$(MAKE) -C firmware test

# The operator page's JavaScript (probescan serve): three.js and esbuild from npm at the
# versions of web-frontend/package-lock.json (npm ci), bundled into one static file that
# the server serves (no CDN). Rebuilt only when the lock or the sources change; Debian's
# nodejs and npm are installed when npm is missing.
WEB_BUNDLE := src/probescan/web/static/operator.js
WEB_MODULES := web-frontend/node_modules/.package-lock.json

web: $(WEB_BUNDLE)

$(WEB_MODULES): web-frontend/package-lock.json web-frontend/package.json
	@if ! command -v npm >/dev/null; then \
	  echo "installing Debian's nodejs and npm"; \
	  $(SUDO) apt-get install -y --no-install-recommends nodejs npm \
	    || { $(SUDO) apt-get update && $(SUDO) apt-get install -y --no-install-recommends nodejs npm; }; \
	fi
	cd web-frontend && npm ci --no-audit --no-fund
	@touch $(WEB_MODULES)

$(WEB_BUNDLE): $(WEB_MODULES) $(wildcard web-frontend/src/*.js)
	cd web-frontend && npm run build

# The browser the operator page's tests drive (tests/web/test_browser.py, Playwright over
# Debian's chromium, headless; no browser download): installed when missing.
BROWSER_PACKAGES := chromium chromium-driver

browser:
	@if [ ! -x /usr/bin/chromium ]; then \
	  echo "installing the browser for the page's tests: $(BROWSER_PACKAGES)"; \
	  $(SUDO) apt-get install -y --no-install-recommends $(BROWSER_PACKAGES) \
	    || { $(SUDO) apt-get update \
	         && $(SUDO) apt-get install -y --no-install-recommends $(BROWSER_PACKAGES); }; \
	fi

test: $(STAMP) firmware web browser
	$(VENV)/bin/ruff check src tests benchmarks
	$(PY) -m pytest -m "not slow"

test-slow: $(STAMP)
	$(PY) -m pytest -m slow

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks

bench: $(STAMP)
	$(PY) benchmarks/bench_calibration.py

lock: $(STAMP)
	$(PY) -m pip freeze --all --exclude-editable | grep -v '^pip==' > requirements.lock.new
	@echo "review requirements.lock.new, then move it over requirements.lock"

clean:
	rm -rf $(VENV) probescan-demo .pytest_cache .ruff_cache
