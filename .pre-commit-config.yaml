# The checks of .ci/run that are quick enough for every commit (pip install pre-commit, then
# `pre-commit install`); they run the tools of the project's own environment.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --force-exclude --check
        language: system
        types: [python]
      - id: mypy
        name: mypy (src/)
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        types: [python]
      - id: layers
        name: layer contracts (lint-imports)
        entry: .venv/bin/lint-imports
        language: system
        pass_filenames: false
        types: [python]
