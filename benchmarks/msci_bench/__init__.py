"""What the benchmark scripts in benchmarks/ share; each script stays one command (`python benchmarks/<name>.py`),
which puts benchmarks/ on the import path, so `import msci_bench` needs no path changes.

- `suites`: the methods side_by_side.py trains (their lerobot-train arguments and lerobot-eval variants)
- `tasks`: the simulated tasks: demo recording, evaluation env arguments, metrics
- `runs`: running the CLIs (`run_cli`), and the side-by-side run cache: train, evaluate and time a method,
  reusing finished runs only for the same settings
- `stats`: statistics and the project's claims (targets) judged from a side-by-side run
- `results`: writing any benchmark's results: markdown, the raw numbers as JSON, PNG plots
- `report`: side_by_side.py's report
- `overrides`: `--policy.*` arguments read as lerobot-train and lerobot-eval read them
- `latency`: `select_action` timing
- `tiny_policy`: small msci policies for the tests and the smoke runs
- `toy_dataset`: the offline toy dataset of examples/make_toy_dataset.py
"""
