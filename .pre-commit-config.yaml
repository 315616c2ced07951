# pre-commit (https://pre-commit.com): `pip install -e ".[lint]"`, then `pre-commit install`
# once, or `pre-commit run --all-files`. Every hook is a local command from the lint extra,
# so the versions are the project's and nothing is downloaded.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (configuration in pyproject.toml)
        entry: mypy
        language: system
        types: [python]
        pass_filenames: false
      - id: trailing-whitespace
        name: trim trailing whitespace
        entry: trailing-whitespace-fixer
        language: system
        types: [text]
      - id: end-of-file-fixer
        name: fix end of files
        entry: end-of-file-fixer
        language: system
        types: [text]
