VENV ?= .venv
PY := $(VENV)/bin/python
RIG := $(VENV)/bin/rig

.PHONY: demo test lint docs wheel venv bench paper-cases mutate clean station-screenshots

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	$(PY) -m rig.kernels build
	touch $@

venv: $(VENV)/.installed

demo: venv
	mkdir -p runs
	$(RIG) replay closed_centre_ehps --out runs/demo.mcap
	$(RIG) inspect runs/demo.mcap
	$(RIG) inspect runs/demo.mcap --plot sensors.load_pressure_bar sensors.torsion_bar_torque_nm sensors.steering_wheel_angle_deg -o runs/demo.png

# the suite on every CPU, then the real-clock tests alone (beside the rest, a 2-core
# machine starves a daemon on a real clock of its deadlines)
test: venv
	$(PY) -m pytest -m "not real_clock"
	$(PY) -m pytest -m real_clock -n 0

# ruff (pycodestyle, pyflakes, bugbear, pyupgrade, isort) over the tree, mypy over rig/
lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

# the documentation site, strictly: a broken link or a page left out of the nav fails it
docs: venv
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet

# the wheel, installed into a fresh venv outside the checkout and run from an empty folder
wheel: venv
	rm -rf dist
	$(PY) -m build --wheel --outdir dist . >/dev/null
	$(PY) tools/wheel_smoke.py dist/*.whl

# the station's pages in a real browser, their screenshots into docs/ (Debian's chromium and
# chromium-driver)
station-screenshots: venv
	RIG_STATION_SCREENSHOTS=docs $(PY) -m pytest tests/test_station_browser.py -m real_clock -n 0

bench: venv
	$(PY) benchmarks/replay_speed.py

# mutation testing of one module (not in CI: minutes to an hour a module on two cores)
mutate: venv
	$(PY) -m pip install -q cosmic-ray
	$(PY) tools/mutate.py $(MODULE)

paper-cases: venv
	$(PY) tools/studies/closed_centre_ehps.py --out-dir docs

clean:
	rm -rf runs site dist build
