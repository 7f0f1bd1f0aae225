"""
The layering of docs/architecture.md, enforced on the source.

Every module of the package belongs to the layer of its folder. A layer may import only the
layers listed for it here (and the standard library and third-party packages), and no module
outside ``nodes/`` imports rclpy or a ROS Python message package. ``model/`` imports nothing of
the package outside itself.
"""
import ast
from pathlib import Path

import pytest

from helpers import REPO

PACKAGE = REPO / 'gear_rig_sim'

#: layer -> the layers it may import (itself always)
ALLOWED = {
    'model': set(),
    'common': set(),
    'response': {'model'},
    'orbits': {'model'},
    'sweep': {'model', 'response', 'common'},
    'bag': {'model', 'common'},
    'viz': {'model', 'response', 'orbits', 'sweep', 'bag', 'common'},
    'scale': {'model', 'response', 'orbits', 'sweep', 'common'},
    'study': {'model', 'response', 'orbits', 'sweep', 'viz', 'scale', 'common'},
    'nodes': {'model', 'response', 'orbits', 'sweep', 'bag', 'viz', 'common'},
    'cli': {'model', 'response', 'orbits', 'sweep', 'bag', 'viz', 'scale', 'study', 'common',
            'nodes'},
}
#: imports that make a module ROS-dependent
ROS_PREFIXES = ('rclpy', 'rcl_interfaces', 'std_msgs', 'sensor_msgs', 'std_srvs',
                'diagnostic_msgs', 'rosgraph_msgs', 'builtin_interfaces')


def modules():
    for path in sorted(PACKAGE.rglob('*.py')):
        rel = path.relative_to(PACKAGE)
        yield path, rel.parts[0] if len(rel.parts) > 1 else None


def imported(path: Path):
    """Every absolute module name a file imports, relative imports resolved in the package."""
    rel = path.relative_to(PACKAGE.parent).with_suffix('')
    pkg = list(rel.parts[:-1]) if rel.name != '__init__' else list(rel.parts[:-1])
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[:len(pkg) - node.level + 1]
                name = '.'.join(base + ([node.module] if node.module else []))
                yield name
                if node.module is None:
                    for a in node.names:
                        yield f'{name}.{a.name}'
            else:
                yield node.module


def test_every_module_is_in_a_known_layer():
    top = {p.name for p in PACKAGE.iterdir() if p.is_file() and p.suffix == '.py'}
    assert top == {'__init__.py'}, f'modules outside any layer: {sorted(top - {"__init__.py"})}'
    for path, layer in modules():
        if layer is not None:
            assert layer in ALLOWED, f'{path}: folder {layer!r} is not a layer of ' \
                                     'docs/architecture.md'


@pytest.mark.parametrize('path,layer', [m for m in modules() if m[1] is not None],
                         ids=lambda x: str(x.relative_to(PACKAGE)) if isinstance(x, Path) else '')
def test_a_module_imports_only_the_layers_below_it(path, layer):
    for name in imported(path):
        parts = name.split('.')
        if parts[0] in ROS_PREFIXES:
            assert layer == 'nodes', f'{path.relative_to(PACKAGE)} imports {name}: only the ' \
                                     'node layer may use ROS'
        if parts[0] == 'gear_rig_sim' and len(parts) > 1 and parts[1] in ALLOWED:
            target = parts[1]
            assert target == layer or target in ALLOWED[layer], \
                f'{path.relative_to(PACKAGE)} ({layer}) imports {name} ({target})'


def test_the_architecture_page_names_every_layer():
    text = (PACKAGE.parent / 'docs' / 'architecture.md').read_text()
    for layer in ALLOWED:
        assert f'`{layer}/`' in text, f'docs/architecture.md does not describe {layer}/'
