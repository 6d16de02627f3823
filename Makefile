# The README's two commands: `make demo` and `make test`. Both set up `.venv/` when it is missing.
PY := .venv/bin/python
STAMP := .venv/.installed

.PHONY: setup demo reproduce test lint bench
# bench: the README's speed figures (evals/bench_data.json, evals/bench_model.json); the pipeline's `speed`
# stage writes its own short evals/speed.json for the report.

$(STAMP): pyproject.toml
	@if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0.so.0; then \
		echo "installing libusb-1.0-0 (needed by open3d)"; \
		(apt-get update -qq && apt-get install -y -qq libusb-1.0-0) || \
		{ echo "error: open3d needs the Debian package libusb-1.0-0; install it as root: apt-get install libusb-1.0-0"; exit 1; }; \
	fi
	@test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev]"
	@touch $(STAMP)

setup: $(STAMP)

# demo: the quick profile (params.yaml + params-quick.yaml) of every stage, in demo/, one process (psvnet/demo.py).
demo: $(STAMP)
	PATH="$(CURDIR)/.venv/bin:$$PATH" $(PY) -m psvnet.demo

# reproduce: the evidence run, `dvc repro` of params.yaml; its outputs are the committed evals/ and reports/.
# One torch thread per process: float results (and so every training) do not depend on the machine's core count;
# the committed outputs were computed so (OMP_NUM_THREADS=2 is faster on 2 cores, not bit-identical to them).
# `make reproduce FORCE=1` reruns every stage (the run timed in one piece in the README).
reproduce: $(STAMP)
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 PATH="$(CURDIR)/.venv/bin:$$PATH" $(PY) -m psvnet.demo --evidence $(if $(FORCE),--force)

test: $(STAMP)
	PATH="$(CURDIR)/.venv/bin:$$PATH" $(PY) -m pytest -q -n 2 --dist loadfile

lint: $(STAMP)
	.venv/bin/ruff check .

# The README's speed tables quote these two files (medians of 5 runs, each baseline in the same run).
bench: $(STAMP)
	.venv/bin/psvdata bench --repeats 5 --json evals/bench_data.json
	.venv/bin/psvnet bench --repeats 5 --variants both --end-to-end --json evals/bench_model.json
