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


def test_a_description_and_its_reinit_note_are_not_run_together():
    """
    The note a re-initialising parameter gets is joined with punctuation.

    Not run on as a second sentence ("... CB both Re-initialises ...").
    """
    for p in PARAMETERS:
        [row] = [r for r in param_docs.render_table().splitlines()
                 if r.startswith(f'| `{p.name}`')]
        cell = row.rstrip(' |').rsplit(' | ', 1)[1]
        assert cell.startswith(p.description)
        rest = cell[len(p.description):]
        assert (rest == '') != p.reinit, p.name
        assert not rest or rest[0] in ';,.', (p.name, cell)
    assert any(p.reinit for p in PARAMETERS)


def test_render_table_takes_any_table():
    from gear_rig_sim.bag.settings import PARAMETERS as RECORDER
    text = param_docs.render_table(RECORDER)
    assert [r.split(' | ')[0][3:-1] for r in text.splitlines()[2:]] == [p.name for p in RECORDER]
    assert param_docs.render_table() == param_docs.render_table(PARAMETERS)


def test_every_test_named_in_the_reliability_table_exists():
    import re
    root = param_docs.ROOT
    text = (root / 'docs' / 'reliability.md').read_text()
    named = re.findall(r'`(test/[\w/]+\.py)::(\w+)`', text)
    assert named
    for path, name in named:
        assert re.search(rf'^def {name}\(', (root / path).read_text(), re.M), f'{path}::{name}'
