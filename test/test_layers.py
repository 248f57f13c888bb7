# Copyright 2026 The ballscrew_thermal authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
The layers point one way: core <- io <- twin <- nodes <- commands, cli; the benchmarks on top.

Each module is imported alone in a fresh process (forked from one that has
loaded only numpy, scipy and PyYAML, which no rule is about) and what it
loaded is checked: core, io and twin load neither rclpy nor the ament index
(the config files are package data); core nothing of io, twin, nodes or
commands; io nothing above it; twin no nodes or commands; nodes no commands;
nothing of the package the benchmarks. grimp's import graph
(every import statement, also those inside functions) checks the same order
statically and that no modules import each other in a cycle.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'ballscrew_thermal'
#: From the top layer down: a layer may import those below it, never those above.
LAYERS = tuple(f'{PACKAGE}.{name}' for name in ('cli', 'commands', 'nodes', 'twin', 'io', 'core'))
#: What importing a module of each layer must not load (prefixes of module names).
FORBIDDEN = {
    # the config files are package data (importlib.resources): no ament index below nodes
    f'{PACKAGE}.core': ('rclpy', 'ament_index_python', f'{PACKAGE}.io', f'{PACKAGE}.twin',
                        f'{PACKAGE}.nodes', f'{PACKAGE}.commands', f'{PACKAGE}.cli'),
    f'{PACKAGE}.io': ('rclpy', 'ament_index_python', f'{PACKAGE}.twin', f'{PACKAGE}.nodes',
                      f'{PACKAGE}.commands', f'{PACKAGE}.cli'),
    f'{PACKAGE}.twin': ('rclpy', 'ament_index_python', f'{PACKAGE}.nodes',
                        f'{PACKAGE}.commands', f'{PACKAGE}.cli'),
    f'{PACKAGE}.nodes': (f'{PACKAGE}.commands', f'{PACKAGE}.cli'),
    PACKAGE: ('benchmarks',),
    # the harness builds on the package's layers, not on its command line
    'benchmarks': (f'{PACKAGE}.cli',),
}
#: What the benchmarks take from the command line's package: its argument types, its progress
#: bars.
HARNESS_COMMANDS = {f'{PACKAGE}.commands', f'{PACKAGE}.commands.argtypes',
                    f'{PACKAGE}.commands.progress'}

#: Run in one process: preload what no rule is about, then fork once per module.
DRIVER = r"""
import importlib, json, os, sys
for name in ('numpy', 'scipy', 'scipy.linalg', 'scipy.optimize', 'yaml'):
    importlib.import_module(name)
for module in sys.argv[1:]:
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(read)
        try:
            importlib.import_module(module)
            loaded = sorted(m for m in sys.modules if m.split('.')[0] in (
                'rclpy', 'ament_index_python', 'ballscrew_thermal', 'benchmarks'))
            out = {'module': module, 'loaded': loaded}
        except BaseException as err:
            out = {'module': module, 'error': f'{type(err).__name__}: {err}'}
        with os.fdopen(write, 'w') as stream:
            stream.write(json.dumps(out))
        os._exit(0)
    os.close(write)
    with os.fdopen(read) as stream:
        text = stream.read()
    os.waitpid(pid, 0)
    print(text, flush=True)
"""


def module_names(top: str) -> list[str]:
    """Every module of the package ``top`` by its files, without importing any."""
    names = []
    for path in sorted((ROOT / top).rglob('*.py')):
        parts = path.relative_to(ROOT).with_suffix('').parts
        names.append('.'.join(parts[:-1] if parts[-1] == '__init__' else parts))
    return names


MODULES = module_names(PACKAGE) + module_names('benchmarks')


@pytest.fixture(scope='module')
def loaded() -> dict[str, dict[str, object]]:
    """Import each module alone; return what it loaded, by module name."""
    done = subprocess.run([sys.executable, '-c', DRIVER, *MODULES], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    results = [json.loads(line) for line in done.stdout.splitlines() if line.startswith('{')]
    return {r['module']: r for r in results}


def forbidden_for(module: str) -> tuple[str, ...]:
    """Prefixes ``module`` must not load: those of its layer and of every package above it."""
    return tuple(p for key, prefixes in FORBIDDEN.items()
                 if module == key or module.startswith(key + '.') for p in prefixes)


def loads(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + '.')


@pytest.mark.parametrize('module', MODULES)
def test_a_module_imported_alone_loads_nothing_above_its_layer(loaded, module):
    result = loaded[module]
    assert 'error' not in result, result.get('error')
    bad = sorted(name for name in result['loaded']
                 for prefix in forbidden_for(module) if loads(name, prefix))
    if module.split('.')[0] == 'benchmarks':
        bad += sorted(name for name in result['loaded']
                      if loads(name, f'{PACKAGE}.commands') and name not in HARNESS_COMMANDS)
    assert not bad, f'importing {module} loads {bad}'


def test_every_module_was_imported(loaded):
    assert sorted(loaded) == sorted(MODULES)
    assert {'rclpy'} & set(loaded[f'{PACKAGE}.nodes.thermal_model']['loaded'])  # it can fail


def graph(required_module):
    grimp = required_module('grimp')
    # TYPE_CHECKING imports are for annotations only: they run never
    return grimp.build_graph(PACKAGE, 'benchmarks', exclude_type_checking_imports=True,
                             cache_dir=None)


def test_no_import_statement_points_up_a_layer(required_module):
    illegal = graph(required_module).find_illegal_dependencies_for_layers(
        layers=('benchmarks', *LAYERS))
    found = sorted(f'{route_head} -> {route_tail}'
                   for dependency in illegal for route in dependency.routes
                   for route_head in route.heads for route_tail in route.tails)
    assert not found, 'imports against the layers:\n' + '\n'.join(found)


def test_no_modules_import_each_other(required_module):
    imports = graph(required_module)
    edges = {m: sorted(imports.find_modules_directly_imported_by(m)) for m in imports.modules}
    cycles = [sorted(c) for c in strongly_connected(edges) if len(c) > 1]
    assert not cycles, f'modules importing each other: {cycles}'


def strongly_connected(edges: dict[str, list[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of a directed graph, iteratively."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(edges.get(root, ())))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(edges.get(child, ()))))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    components.append(component)
    return components
