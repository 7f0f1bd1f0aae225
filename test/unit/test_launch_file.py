"""
The launch file names real executables.

Presets and parameters (launch_ros is not installable here, so it is checked statically).
"""
import ast
import re

import yaml

from helpers import REPO

ROOT = REPO


def test_launch_file_refers_to_what_the_package_installs():
    src = (ROOT / 'launch' / 'rig_sweep.launch.py').read_text()
    tree = ast.parse(src)
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
               for n in tree.body)
    setup = (ROOT / 'setup.py').read_text()
    for exe in re.findall(r"executable='(\w+)'", src):
        assert f"'{exe} = gear_rig_sim." in setup or f'"{exe} = gear_rig_sim.' in setup, exe
    preset = re.search(r"'preset', default_value='([\w.]+)'", src).group(1)
    assert (ROOT / 'config' / preset).is_file()
    sweep = yaml.safe_load((ROOT / 'config' / preset).read_text())['sweep_node']
    assert 'output_dir' in sweep['ros__parameters']
    from gear_rig_sim.model.params import BY_NAME
    assert {'real_time_factor', 'paused'} <= set(BY_NAME)
    assert "'launch/*.py'" in setup or 'launch' in setup
