"""
The ROS 2 linters over the package, as ament_lint_auto runs them on a Jazzy build farm.

ament_flake8 uses its own configuration (max line length 99, the ament ignores); ament_pep257
uses the ament convention (pydocstyle, with D100-D107, D203, D212 and D404 ignored, so a
multi-line docstring's summary sits on the line after the opening quotes). The flake8 plugins
that rosdep installs beside ament_flake8 on a full ROS install (import order, quotes, builtins)
are not PyPI dependencies here; the checks of flake8 itself all run.
"""
import pytest

from helpers import REPO

PATHS = [str(REPO / p) for p in ('gear_rig_sim', 'test', 'bench', 'tools', 'launch', 'setup.py')]


@pytest.mark.slow
@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    from ament_flake8.main import main_with_errors
    rc, errors = main_with_errors(argv=PATHS)
    assert rc == 0, f'{len(errors)} code style errors:\n' + '\n'.join(errors)


@pytest.mark.slow
@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    from ament_pep257.main import main
    rc = main(argv=PATHS)
    assert rc == 0, 'docstring style errors (printed above)'
