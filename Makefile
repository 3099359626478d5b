# Every target installs what it needs first (scripts/setup.sh is a no-op when nothing changed).
VENV := .venv
PY := $(VENV)/bin/python
DATASET ?= data/dataset
OUT ?= results

.PHONY: setup run test lint bench eval sim

setup:
	@bash scripts/setup.sh

run: setup
	@bash scripts/run.sh

# Two workers, one test file each at a time: a file's module fixtures (servers, browsers) are built once. On
# this 2-core machine the suite took 6 min 49 s this way and 8 min 53 s serially (same checkout, same hour).
test: setup
	$(PY) -m ruff check .
	$(PY) -m pytest -n 2 --dist loadfile

lint: setup
	$(PY) -m ruff check .

bench: setup
	@mkdir -p $(OUT)
	$(VENV)/bin/tigrasp bench reconstruct --dataset $(DATASET) --out $(OUT)/bench_reconstruct.json
	$(VENV)/bin/tigrasp bench pipeline --dataset $(DATASET) --out $(OUT)/bench_pipeline.json
	$(VENV)/bin/tigrasp bench service --out $(OUT)/bench_service.json

eval: setup
	@mkdir -p $(OUT)
	$(VENV)/bin/tigrasp eval transfer --dataset $(DATASET) --out $(OUT)/eval_transfer.json
	$(VENV)/bin/tigrasp eval grasps --dataset $(DATASET) --out $(OUT)/eval_grasps.json
	$(VENV)/bin/tigrasp eval novel --dataset $(DATASET) --out $(OUT)/eval_novel.json

sim: setup
	@mkdir -p $(OUT)
	$(VENV)/bin/tigrasp sim --dataset $(DATASET) --out $(OUT)/sim.json
