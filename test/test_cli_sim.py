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


"""The ``simulate``, ``bench`` and ``reproduce`` subcommands, called as ``main([...])``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from ballscrew_thermal.cli import main
from ballscrew_thermal.core.params import BOUNDARY_OVERRIDES, default_config, load_conditions

from benchmarks.solver import main as solver_bench


def test_simulate_writes_summary_and_plots(tmp_path, capsys):
    out = tmp_path / 'c2'
    assert main(['simulate', '--condition', '2', '--dx', '0.002', '--times', '1800,10800',
                 '--out', str(out)]) == 0
    summary = json.loads((out / 'summary.json').read_text())
    for key in ('s_m', 't_s', 'T_C', 'E_um', 'sensors', 'deviation_um', 'targets_m'):
        assert key in summary
    assert summary['t_s'] == [1800.0, 10800.0]
    assert len(summary['s_m']) == 900 and len(summary['T_C'][0]) == 900
    assert summary['targets_m'] == pytest.approx(np.arange(0, 0.801, 0.05).tolist())
    dev = np.array(summary['deviation_um'])
    assert dev.shape == (2, 17)
    # deviation = growth at the nut mid-length s = 0.46 + x + 0.06 (docs/data_contract.md)
    s = np.array(summary['s_m'])
    e = np.array(summary['E_um'][-1])
    assert dev[-1, -1] == pytest.approx(np.interp(1.32, s, e), abs=0.05)
    assert set(summary['sensors']) == {'front_bearing', 'rear_bearing', 'nut'}
    assert (out / 'temperature_deviation.png').stat().st_size > 10000
    assert (out / 'sensors.png').stat().st_size > 10000
    assert 'deviation at 0.8 m' in capsys.readouterr().out


def test_simulate_refuses_bad_input_without_traceback(tmp_path, capsys):
    assert main(['simulate', '--condition', '9', '--out', str(tmp_path)]) == 1
    assert "ERROR: --condition: '9' is not in" in capsys.readouterr().err
    assert main(['simulate', '--condition', '2', '--solver', 'explicit', '--dt', '1',
                 '--out', str(tmp_path)]) == 1
    assert 'largest stable step is dt_s = 0.02511' in capsys.readouterr().err
    bad = tmp_path / 'bad.yaml'
    bad.write_text('screw: {length_m: 1.8}\n')
    assert main(['simulate', '--condition', '2', '--config', str(bad),
                 '--out', str(tmp_path)]) == 1
    assert f'ERROR: {bad}: screw.diameter_m: missing key' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(['simulate', '--condition', '2', '--dx', '-1', '--out', str(tmp_path)])
    assert 'must be positive' in capsys.readouterr().err


def test_bench_quick_prints_the_figures(capsys):
    assert solver_bench(['--quick', '--json']) == 0
    fig = json.loads(capsys.readouterr().out)
    for key in ('implicit_s', 'explicit_s', 'speedup', 'max_abs_dT_K', 'max_abs_dE_um'):
        assert key in fig
    assert fig['speedup'] > 20.0
    assert fig['max_abs_dT_K'] < 0.05 and fig['max_abs_dE_um'] < 0.2
    assert abs(fig['energy_residual']) < 1e-6


@pytest.mark.parametrize('name', ['1', '2', '3', '4', '5', 'A', 'B'])
def test_simulate_every_paper_condition(tmp_path, name):
    out = tmp_path / name
    assert main(['simulate', '--condition', name, '--dx', '0.004', '--out', str(out)]) == 0
    summary = json.loads((out / 'summary.json').read_text())
    # the condition's boundary overrides (Table 4 for A, B) are the ones simulated
    for key, value in load_conditions()[name].overrides.items():
        assert summary['boundary'][key] == value, key
    duration = 5400.0 if name == '5' else 10800.0
    assert summary['t_s'][-1] == duration
    temps = np.array(summary['T_C'])
    assert temps.min() >= 20.0 - 1e-9  # nothing cools below ambient
    assert np.all(np.diff(np.array(summary['deviation_um'])[-1]) > -1e-9)  # grows outwards
    assert (out / 'temperature_deviation.png').exists() and (out / 'sensors.png').exists()


def test_simulate_table4_b_is_a_plus_the_nut_alone(tmp_path):
    """
    Superpose the heat sources: B - A equals a run with only their difference.

    With fixed convection the model is linear in the heat fluxes, so A and B
    must share motion and convection; the difference run N keeps both and
    sets every heat flux to B's minus A's (the nut's alone, in Table 4).
    """
    data = yaml.safe_load(default_config('working_conditions.yaml').read_text())['conditions']
    a, b = data['A'], data['B']
    assert a['segments'] == b['segments']
    assert set(a['overrides']) == set(b['overrides']) == set(BOUNDARY_OVERRIDES)
    h_key = 'h_forced_w_per_m2_k'
    assert a['overrides'][h_key] == b['overrides'][h_key]
    diff = {k: b['overrides'][k] - a['overrides'][k] for k in BOUNDARY_OVERRIDES if k != h_key}
    assert [k for k, v in diff.items() if v != 0.0] == ['q_nut_w_per_m2']
    n = {'description': 'B - A', 'segments': b['segments'],
         'overrides': {**diff, h_key: b['overrides'][h_key]}}
    conditions = tmp_path / 'conditions.yaml'
    conditions.write_text(yaml.safe_dump({'conditions': {'A': a, 'B': b, 'N': n}}))
    runs = {}
    for name in ('A', 'B', 'N'):
        out = tmp_path / name
        assert main(['simulate', '--condition', name, '--conditions', str(conditions),
                     '--dx', '0.004', '--no-plots', '--out', str(out)]) == 0
        runs[name] = json.loads((out / 'summary.json').read_text())
    dev = {k: np.array(v['deviation_um']) for k, v in runs.items()}
    rise = {k: np.array(v['T_C']) - 20.0 for k, v in runs.items()}
    assert dev['N'][-1, -1] > 1.0  # the nut alone grows the screw noticeably
    # summary values are rounded to 1e-4 um and 1e-5 K
    np.testing.assert_allclose(dev['B'] - dev['A'], dev['N'], rtol=0, atol=5e-4)
    np.testing.assert_allclose(rise['B'] - rise['A'], rise['N'], rtol=0, atol=5e-5)


def test_simulate_runs_a_model_with_effects_as_it_is(tmp_path):
    """A model.yaml with effects (as close-loop writes it) changes what simulate reports."""
    data = yaml.safe_load(default_config('dk1200_x_axis.yaml').read_text())
    data['effects'] = {'structure_growth': {'coeff_um_per_m': 10.0, 'tau_s': 600.0},
                       'sensor_lag': {'tau_s': 300.0, 'gain': 0.5}}
    model = tmp_path / 'model.yaml'
    model.write_text(yaml.safe_dump(data))
    runs = {}
    for name, extra in (('plain', []), ('effects', ['--config', str(model)])):
        out = tmp_path / name
        assert main(['simulate', '--condition', '2', '--dx', '0.004', '--no-plots',
                     '--out', str(out), *extra]) == 0
        runs[name] = json.loads((out / 'summary.json').read_text())
    plain, eff = runs['plain'], runs['effects']
    # structure growth: + 10 um/m * x once the activity (tau 600 s) has settled after 3 h
    added = np.array(eff['deviation_um'][-1]) - np.array(plain['deviation_um'][-1])
    assert added == pytest.approx(10.0 * np.array(plain['targets_m']), abs=0.01)
    # the screw itself is the same; the housing sensor sees half the shaft's rise
    assert eff['E_um'] == plain['E_um']
    rise_plain = plain['sensors']['front_bearing'][-1] - 20.0
    rise_eff = eff['sensors']['front_bearing'][-1] - 20.0
    assert rise_eff == pytest.approx(0.5 * rise_plain, rel=0.01)
    assert eff['effects']['structure_growth']['coeff_um_per_m'] == 10.0


def test_simulate_stops_at_the_last_output_time(tmp_path, capsys):
    out = tmp_path / 'early'
    assert main(['simulate', '--condition', '1', '--times', '0,600', '--dx', '0.002',
                 '--no-plots', '--out', str(out)]) == 0
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['t_s'] == [0.0, 600.0]
    assert max(summary['T_C'][0]) == 20.0 and summary['deviation_um'][0][-1] == 0.0
    printed = capsys.readouterr().out
    peak = max(summary['T_C'][1])
    assert f'at 600 s: peak {peak:.2f} degC' in printed
