VENV ?= .venv
PY := $(VENV)/bin/python
RIG := $(VENV)/bin/rig

.PHONY: demo test venv bench paper-cases mutate clean

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	$(PY) -m rig.kernels build
	touch $@

venv: $(VENV)/.installed

demo: venv
	mkdir -p runs
	$(RIG) replay config/closed_centre_ehps/scenarios/sine_25deg.toml --out runs/demo.mcap
	$(RIG) inspect runs/demo.mcap
	$(RIG) inspect runs/demo.mcap --plot sensors.load_pressure_bar sensors.torsion_bar_torque_nm sensors.steering_wheel_angle_deg -o runs/demo.png

# the suite on every CPU, then the real-clock tests alone (beside the rest, a 2-core
# machine starves a daemon on a real clock of its deadlines)
test: venv
	$(PY) -m pytest -m "not real_clock"
	$(PY) -m pytest -m real_clock -n 0

bench: venv
	$(PY) benchmarks/replay_speed.py

# mutation testing of one module (not in CI: minutes to an hour a module on two cores)
mutate: venv
	$(PY) -m pip install -q cosmic-ray
	$(PY) tools/mutate.py $(MODULE)

paper-cases: venv
	$(PY) tools/studies/closed_centre_ehps.py --out-dir docs

clean:
	rm -rf runs
