"""
Every launch route into the installed sim_node and sweep_node refuses bad input.

Exit 2 and one line naming the parameter (or the file) and the reason, never a traceback:
``-p`` and ``--params-file``, started the way ``ros2 run`` starts them.
"""
import os

import pytest

from helpers import run_executable


@pytest.mark.parametrize('args,name', [
    (['-p', 'ratio:=0.5'], 'ratio'),
    (['-p', 'average_steps:=0'], 'average_steps'),
    (['-p', 'f_start:=nan'], 'f_start'),
    (['-p', 'excitation_amplitude:=0.5'], 'excitation_amplitude'),
    (['-p', 'f_strat:=2000.0'], 'f_strat'),
    (['-p', 'ratio:=1.0000001'], 'ratio'),
    (['-p', 'f_stop:=1e9'], 'f_stop'),
    (['-p', 'direction:=sideways'], 'direction'),
])
def test_sweep_node_refuses_a_bad_p_value_naming_it(ros_env, tmp_path, args, name):
    rc, err = run_executable('sweep_node', ['--ros-args', *args, '-p',
                                            f'output_dir:={tmp_path}'], ros_env)
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith(f'sweep_node: error: {name}: '), err
    assert os.listdir(tmp_path) == []


def _yaml(tmp_path, text, name='params.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize('exe', ['sim_node', 'sweep_node'])
@pytest.mark.parametrize('case,words', [
    ('missing', 'No such file'),
    ('malformed', 'not valid YAML'),
    ('wrong key', 'has no section for'),
    ('typo', 'unknown parameter'),
    ('not a number', 'expected a number'),
])
def test_a_bad_params_file_is_exit_2_with_one_line(ros_env, tmp_path, exe, case, words):
    param = {'sim_node': 'mesh_frequency', 'sweep_node': 'f_start'}[exe]
    text = {'missing': None,
            'malformed': f'{exe}:\n  ros__parameters:\n    {param}: [1, 2\n',
            'wrong key': f'{exe[:-1]}:\n  ros__parameters:\n    {param}: 2000.0\n',
            'typo': f'{exe}:\n  ros__parameters:\n    {param}x: 2000.0\n',
            'not a number': f'{exe}:\n  ros__parameters:\n    {param}: "abc"\n'}[case]
    path = str(tmp_path / 'absent.yaml') if text is None else _yaml(tmp_path, text)
    rc, err = run_executable(exe, ['--ros-args', '--params-file', path], ros_env)
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith(f'{exe}: error: ') and words in err[0], err
    if case in ('typo', 'not a number'):
        assert param in err[0]
    else:
        assert path in err[0]


def test_a_p_value_that_is_not_yaml_is_exit_2(ros_env):
    rc, err = run_executable('sim_node', ['--ros-args', '-p', 'backlash:=[1,'], ros_env)
    assert rc == 2 and len(err) == 1 and err[0].startswith('sim_node: error: -p backlash: ')
