"""Packaging tests: package.xml, the ament index lookup `ros2 run` does, and a colcon build."""
import ast
import os
import shutil
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from helpers import REPO

PACKAGE = 'gear_rig_sim'

# ROS packages a module may import, each of which needs an <exec_depend> in package.xml.
ROS_PACKAGES = {
    'rclpy', 'std_msgs', 'sensor_msgs', 'rosgraph_msgs', 'diagnostic_msgs', 'std_srvs',
    'rcl_interfaces', 'builtin_interfaces',
}

# Never copied into the fresh colcon workspace.
NOT_SOURCE = {'.git', '.venv', 'build', 'install', 'log', 'runs', '.pytest_cache'}


def declared_console_scripts():
    """
    Return the executable names from setup.py's entry_points['console_scripts'].

    The entry points are read as a literal dict.
    """
    tree = ast.parse((REPO / 'setup.py').read_text(), filename='setup.py')
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'setup':
            for keyword in node.keywords:
                if keyword.arg == 'entry_points':
                    entry_points = ast.literal_eval(keyword.value)
                    return [spec.split('=')[0].strip()
                            for spec in entry_points['console_scripts']]
    raise AssertionError('setup.py declares no entry_points')


def imported_top_level_packages(source, filename='<string>'):
    """Top-level names of every absolute `import X` / `from X import ...` in a module."""
    names = set()
    for node in ast.walk(ast.parse(source, filename=filename)):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
    return names


def exec_depends():
    root = ET.parse(REPO / 'package.xml').getroot()
    return {element.text.strip() for element in root.findall('exec_depend')}


def shebang_interpreter(script):
    first_line = Path(script).read_text().splitlines()[0]
    assert first_line.startswith('#!'), f'{script} has no shebang: {first_line!r}'
    return first_line[2:].strip().split()[0]


def assert_runs_with_this_python(script):
    """Check that the generated script uses this interpreter's environment (the venv)."""
    interpreter = shebang_interpreter(script)
    assert os.access(interpreter, os.X_OK), f'{script}: interpreter {interpreter} missing'
    assert Path(interpreter).parent.resolve() == Path(sys.executable).parent.resolve(), (
        f'{script} runs {interpreter}, but the tests run {sys.executable}')


def test_package_xml_is_format_3_ament_python():
    root = ET.parse(REPO / 'package.xml').getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == PACKAGE
    assert root.findtext('export/build_type') == 'ament_python'
    assert root.findtext('version') == '0.1.0'


def test_import_scanner_sees_ros_imports():
    # Guards the next test against passing vacuously because the scanner is broken.
    source = (
        'import os\n'
        'import rclpy.node\n'
        'from sensor_msgs.msg import JointState\n'
        'from . import model\n'
        'def f():\n'
        '    from std_srvs.srv import Trigger\n'
    )
    assert imported_top_level_packages(source) & ROS_PACKAGES == {
        'rclpy', 'sensor_msgs', 'std_srvs'}


def test_every_ros_import_has_an_exec_depend():
    declared = exec_depends()
    missing = {}
    for module in sorted((REPO / PACKAGE).rglob('*.py')):
        used = imported_top_level_packages(module.read_text(), filename=str(module))
        undeclared = sorted((used & ROS_PACKAGES) - declared)
        if undeclared:
            missing[str(module.relative_to(REPO))] = undeclared
    assert not missing, f'imports without an <exec_depend> in package.xml: {missing}'


def test_console_scripts_are_declared():
    assert 'sim_node' in declared_console_scripts()


def test_ament_index_resolves_the_installed_package():
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    prefix = Path(get_package_prefix(PACKAGE))
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).exists()
    assert (Path(get_package_share_directory(PACKAGE)) / 'package.xml').is_file()
    for exe in declared_console_scripts():
        script = prefix / 'lib' / PACKAGE / exe
        assert script.is_file(), f'{script} missing: `ros2 run {PACKAGE} {exe}` would fail'
        assert os.access(script, os.X_OK), f'{script} is not executable'
        assert_runs_with_this_python(script)


def find_colcon():
    candidate = Path(sys.executable).parent / 'colcon'
    if candidate.exists():
        return str(candidate)
    found = shutil.which('colcon')
    assert found, 'colcon not found next to this python nor on PATH (run `make .venv`)'
    return found


def source_files():
    """Repo-relative paths of the source files: tracked plus untracked-but-not-ignored."""
    try:
        listed = subprocess.run(
            ['git', 'ls-files', '-z', '--cached', '--others', '--exclude-standard'],
            cwd=REPO, check=True, capture_output=True).stdout.decode().split('\0')
    except (OSError, subprocess.CalledProcessError):
        listed = [str(p.relative_to(REPO)) for p in REPO.rglob('*') if p.is_file()]
    return [name for name in listed
            if name and Path(name).parts[0] not in NOT_SOURCE
            and '__pycache__' not in Path(name).parts
            and not any(part.endswith('.egg-info') for part in Path(name).parts)
            and (REPO / name).is_file()]


@pytest.mark.colcon
@pytest.mark.slow
def test_colcon_build_of_a_fresh_copy(tmp_path, record_property):
    workspace = tmp_path / 'ws'
    package_dir = workspace / 'src' / PACKAGE
    for name in source_files():
        (package_dir / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, package_dir / name)
    assert (package_dir / 'package.xml').is_file()

    # Build against the venv only: drop the repo's own install/ from the underlay.
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = sys.prefix
    env.pop('COLCON_PREFIX_PATH', None)
    env.pop('PYTHONPATH', None)

    started = time.monotonic()
    result = subprocess.run(
        [find_colcon(), '--log-base', 'log', 'build', '--symlink-install',
         '--base-paths', 'src', '--build-base', 'build', '--install-base', 'install'],
        cwd=workspace, env=env, capture_output=True, text=True, timeout=300)
    elapsed = time.monotonic() - started
    record_property('colcon_build_seconds', round(elapsed, 2))
    print(f'colcon build of a fresh copy took {elapsed:.2f} s')
    assert result.returncode == 0, f'colcon build failed:\n{result.stdout}\n{result.stderr}'

    prefix = workspace / 'install' / PACKAGE
    sim_node = prefix / 'lib' / PACKAGE / 'sim_node'
    assert sim_node.is_file() and os.access(sim_node, os.X_OK)
    assert_runs_with_this_python(sim_node)
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).exists()
    assert (prefix / 'share' / PACKAGE / 'package.xml').is_file()

    # The README's route: after `source install/setup.bash` the ament index finds the
    # package and `import gear_rig_sim` comes from the built copy.
    probe = (
        'from ament_index_python.packages import get_package_prefix; '
        'import gear_rig_sim; '
        f'print(get_package_prefix("{PACKAGE}")); print(gear_rig_sim.__file__)'
    )
    sourced = subprocess.run(
        ['bash', '-c', f'source install/setup.bash && "{sys.executable}" -c \'{probe}\''],
        cwd=workspace, env=env, capture_output=True, text=True, timeout=60)
    assert sourced.returncode == 0, sourced.stderr
    found_prefix, module_file = sourced.stdout.split()
    assert Path(found_prefix).resolve() == prefix.resolve()
    assert Path(module_file).resolve().is_relative_to(package_dir.resolve())
