# The same checks as .ci/run, on the files you commit: `pip install pre-commit && pre-commit install`.
# Local hooks, so they use the ruff and mypy of your .venv (the test extras) and the rules in
# pyproject.toml; nothing is downloaded.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy (app/ and model/)
        entry: .venv/bin/mypy
        language: system
        types: [python]
        pass_filenames: false
      - id: stream-generated
        name: stream schema and typedefs are current
        entry: .venv/bin/python -m app.stream_schema --check
        language: system
        files: ^app/stream(_schema)?\.py$|^docs/stream\.schema\.json$|^static/js/stream-types\.js$
        pass_filenames: false
