"""Built-in scenarios of pytest-marl, installed as the package ``pytest_marl_scenarios``.

Each scenario registers through the ``pytest_marl.scenarios`` entry-point group exactly as a third-party package
would (see ``pyproject.toml``). The folder is named ``scenarios/`` in the source tree; it is installed under a
prefixed name so it never shadows a user's own top-level ``scenarios`` package.
"""
