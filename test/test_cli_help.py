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

"""Help on every command and option: a description, an example, a help text per option."""

from __future__ import annotations

import argparse

import pytest

from ballscrew_thermal.cli import build_parser, main as cli_main
from ballscrew_thermal.commands.argtypes import time_list
from ballscrew_thermal.core import plant

from benchmarks import node, recover, replay, solver, stress, twin


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


@pytest.mark.parametrize('name', sorted(subcommands()))
def test_every_command_and_option_has_help_and_an_example(name, capsys):
    parser = subcommands()[name]
    undocumented = [a.dest for a in parser._actions
                    if not a.help and not isinstance(a, argparse._HelpAction)]
    assert undocumented == []
    assert len(parser.description) > 40
    with pytest.raises(SystemExit) as done:
        cli_main([name, '--help'])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert '\nexample' in out and f'\n  ballscrew-thermal {name} ' in out


@pytest.mark.parametrize('bench', [node, recover, replay, solver, stress, twin],
                         ids=lambda m: m.__name__)
def test_every_benchmark_and_option_has_help_and_an_example(bench, capsys):
    parser = bench.build_parser()
    undocumented = [a.dest for a in parser._actions
                    if not a.help and not isinstance(a, argparse._HelpAction)]
    assert undocumented == []
    assert len(parser.description) > 40
    with pytest.raises(SystemExit) as done:
        bench.main(['--help'])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert '\nexample' in out and f'\n  python -m {bench.__name__} ' in out


def test_plant_help_lists_every_effect_with_its_parameters(capsys):
    with pytest.raises(SystemExit):
        cli_main(['plant', '--help'])
    out = ' '.join(capsys.readouterr().out.split())
    for name, spec in plant.REGISTRY.items():
        if name != 'unexplained_source':
            assert f'{name} ({spec.params[0]}=' in out
    assert 'hot_spot (s_m=1, width_m=0.04, power_w=6)' in out


def test_times_are_seconds_or_have_a_unit():
    assert time_list('1800,3600') == [1800.0, 3600.0]
    assert time_list('0.5h, 90min,7200s') == [1800.0, 5400.0, 7200.0]
    with pytest.raises(argparse.ArgumentTypeError, match="'3 hours' is not a time"):
        time_list('1,3 hours')


def test_small_times_get_a_hint(tmp_path, capsys):
    assert cli_main(['simulate', '--condition', '2', '--times', '0.5,1,3', '--no-plots',
                     '--out', str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert 'note: --times are seconds (0.5, 1, 3 s after the start); for hours or minutes ' \
           'write e.g. 0.5h,1h or 30min' in err
