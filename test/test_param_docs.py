"""The config file, the parameter doc and the README table are the parameter table, rendered."""
import yaml

from gear_rig_sim.cli import param_docs
from gear_rig_sim.model.params import PARAMETERS


def test_generated_files_are_up_to_date():
    for path, text in param_docs.targets().items():
        assert path.read_text() == text, (
            f'{path.name} drifted from the parameter table: run '
            '`python -m gear_rig_sim.cli.param_docs --write`')


def test_config_yaml_loads_as_ros_parameters_with_every_default():
    data = yaml.safe_load((param_docs.ROOT / 'config' / 'sim_node.yaml').read_text())
    loaded = data['sim_node']['ros__parameters']
    assert list(loaded) == [p.name for p in PARAMETERS]
    for p in PARAMETERS:
        assert loaded[p.name] == p.default and type(loaded[p.name]) is p.type, p.name
