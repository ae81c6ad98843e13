# The checks .ci/run makes before the tests, run on each commit (CONTRIBUTING.md):
#   pip install -e ".[test,dask,docs,dev]" --config-settings editable_mode=strict && pre-commit install
# Every hook is local and runs the tools of the environment you installed into (`python -m ...`, the
# environment's own python), so ruff is the version pip gave you and mypy sees the installed rprs:
# the card's folders become rprs.* only when installed. Nothing is fetched from anywhere.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: python -m ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        entry: python -m ruff format --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (the installed package)
        entry: python -m mypy
        language: system
        pass_filenames: false
        types: [python]
      - id: mypy-tree
        name: mypy (studies, bench, tests and docs, against the installed package)
        entry: python -m mypy studies bench tests docs
        language: system
        pass_filenames: false
        types: [python]
