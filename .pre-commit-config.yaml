# The linters of the test suite as git hooks: the same tools with the same
# configuration, from the venv (local hooks: nothing is fetched).
#   pip install pre-commit && pre-commit install      # with the venv activated
#   pre-commit run --all-files
repos:
  - repo: local
    hooks:
      - id: ament-flake8
        name: ament_flake8 (test/test_flake8.py)
        entry: ament_flake8 --config test/flake8.ini
        language: system
        types: [python]
        files: ^(ballscrew_thermal|benchmarks|test|config)/|^setup\.py$
      - id: ament-pep257
        name: ament_pep257 (test/test_pep257.py)
        entry: ament_pep257
        language: system
        types: [python]
        files: ^(ballscrew_thermal|benchmarks|test|config)/
      - id: mypy
        name: mypy core and io (test/test_mypy.py)
        entry: python -m mypy --config-file setup.cfg
        language: system
        pass_filenames: false
        files: ^ballscrew_thermal/(core|io)/.*\.py$|^setup\.cfg$
