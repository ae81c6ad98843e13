# The checks .ci/run makes before the tests, run on each commit: `pip install ".[dev]" && pre-commit install`.
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff
      - id: ruff-format
  - repo: local
    hooks:
      - id: mypy
        name: mypy (the installed package; run `pip install .` first)
        entry: mypy
        language: system
        pass_filenames: false
        types: [python]
      - id: mypy-tree
        name: mypy (studies, bench, tests and docs, against the installed package)
        entry: mypy studies bench tests docs
        language: system
        pass_filenames: false
        types: [python]
