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


"""Errors a user can cause in any subcommand end in ``ERROR: ...`` and exit 1, not a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from ballscrew_thermal.cli import main
from ballscrew_thermal.commands import sim
from ballscrew_thermal.core.params import default_config

SIMULATE = ['simulate', '--condition', '4', '--dx', '0.02', '--no-plots', '--out']
PLANT = ['plant', '--condition', '4', '--dx-m', '0.02', '--dt-s', '10', '--out']


@pytest.mark.parametrize('command', [SIMULATE, PLANT], ids=['simulate', 'plant'])
@pytest.mark.parametrize('out, strerror', [
    ('afile', 'File exists'), ('afile/sub', 'Not a directory')])
def test_out_that_cannot_be_created_names_it(tmp_path, capsys, command, out, strerror):
    afile = tmp_path / 'afile'
    afile.write_text('kept')
    assert main(command + [str(tmp_path / out)]) == 1
    assert capsys.readouterr().err.strip() == f'ERROR: {tmp_path / out}: {strerror}'
    assert afile.read_text() == 'kept'


@pytest.mark.skipif(not Path('/proc/self').is_dir(), reason='needs Linux /proc')
def test_out_under_proc_names_it(capsys):
    assert main(SIMULATE + ['/proc/x']) == 1
    assert capsys.readouterr().err.strip() == 'ERROR: /proc/x: No such file or directory'


def test_only_os_errors_are_reported_and_interrupts_still_work(tmp_path, capsys, monkeypatch):
    def fail(exc):
        def func(args):
            raise exc
        monkeypatch.setattr(sim, 'cmd_simulate', func)
        return main(SIMULATE + [str(tmp_path)])

    assert fail(PermissionError(13, 'Permission denied', 'x.json')) == 1
    assert capsys.readouterr().err == 'ERROR: x.json: Permission denied\n'
    assert fail(OSError('no file involved')) == 1
    assert capsys.readouterr().err == 'ERROR: no file involved\n'
    assert fail(KeyboardInterrupt()) == 130
    assert capsys.readouterr().err == 'interrupted\n'
    with pytest.raises(ZeroDivisionError):
        fail(ZeroDivisionError('a programming error'))


@pytest.mark.parametrize('times', [',', ' , ,'])
def test_empty_times_list_says_so(tmp_path, capsys, times):
    with pytest.raises(SystemExit):
        main(SIMULATE[:-1] + ['--times', times, '--out', str(tmp_path)])
    assert 'no times in the list; expected comma separated seconds' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(SIMULATE[:-1] + ['--times', '-5', '--out', str(tmp_path)])
    assert 'times must be finite and >= 0 s' in capsys.readouterr().err


def test_simulate_refuses_a_grid_too_fine_before_running(tmp_path, capsys):
    out = tmp_path / 'out'
    assert main(SIMULATE[:3] + ['--dx', '1e-6', '--out', str(out)]) == 1
    assert 'ERROR: --dx: 1e-06 m is outside the plausible range 0.0001..0.2 m' \
        in capsys.readouterr().err
    machine = yaml.safe_load(default_config('dk1200_x_axis.yaml').read_text())
    machine['screw']['length_m'] = 15.0
    long = tmp_path / 'long.yaml'
    long.write_text(yaml.safe_dump(machine))
    assert main(SIMULATE[:3] + ['--config', str(long), '--dx', '1e-4', '--out', str(out)]) == 1
    assert 'ERROR: --dx: 0.0001 m cuts the 15 m screw into 150000 cells, more than 100000' \
        in capsys.readouterr().err
    assert not out.exists()
    # the plant, the same rule
    assert main(['plant', '--condition', '4', '--dx-m', '1e-6', '--out', str(out)]) == 1
    assert 'ERROR: --dx-m: 1e-06 m is outside the plausible range' in capsys.readouterr().err
    assert not out.exists()


def test_bad_yaml_files_are_named(tmp_path, capsys):
    bad = tmp_path / 'm.yaml'
    bad.write_bytes(b'\xff\xfe')
    assert main(SIMULATE[:-1] + ['--config', str(bad), '--out', str(tmp_path)]) == 1
    assert f'ERROR: {bad}: not UTF-8 text' in capsys.readouterr().err
    bad.write_text('conditions: 5\n')
    assert main(SIMULATE[:-1] + ['--conditions', str(bad), '--out', str(tmp_path)]) == 1
    assert f'ERROR: {bad}: conditions: expected a mapping name -> condition, got 5' \
        in capsys.readouterr().err
