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


"""Parameters: the bundled files load, and every bad file is refused by name."""

from __future__ import annotations

from pathlib import Path
import re
import textwrap

import pytest
import yaml

from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import (
    check_cell_size, check_condition, default_config, load_conditions, load_machine,
    machine_from_mapping, machine_to_mapping, MAX_CELLS, shipped_config_dir)


def test_bundled_machine_holds_the_paper_tables():
    m = load_machine()
    assert (m.screw.length_m, m.screw.diameter_m, m.screw.lead_m) == (1.8, 0.037, 0.012)
    assert (m.screw.travel_start_m, m.screw.travel_m, m.nut.length_m) == (0.46, 0.8, 0.12)
    mat = m.material
    assert (mat.density_kg_per_m3, mat.specific_heat_j_per_kg_k,
            mat.conductivity_w_per_m_k) == (7850.0, 448.0, 70.0)
    assert mat.expansion_per_k == pytest.approx(12e-6)
    assert mat.youngs_modulus_pa == pytest.approx(200e9)
    b, b0 = m.boundary, m.boundary_before_optimisation
    assert (b.q_front_w_per_m2, b.q_rear_w_per_m2, b.q_nut_w_per_m2,
            b.h_forced_w_per_m2_k) == (1788.6, 1027.3, 605.7, 67.2)
    assert (b0.q_front_w_per_m2, b0.q_rear_w_per_m2, b0.q_nut_w_per_m2,
            b0.h_forced_w_per_m2_k) == (2015.0, 1200.0, 565.2, 70.0)
    assert b.h_free_w_per_m2_k == 9.0
    assert (m.front_bearing.width_m, m.rear_bearing.width_m) == (0.026, 0.009)
    assert m.installation.method == 'fixed_supported'


def test_bundled_conditions_hold_tables_4_and_5():
    c = load_conditions()
    assert set(c) == {'1', '2', '3', '4', '5', 'A', 'B'}
    ranges = {k: (c[k].segments[0].p1_m, c[k].segments[0].p2_m) for k in '1234'}
    assert ranges == {'1': (0.0, 0.4), '2': (0.0, 0.8), '3': (0.2, 0.8), '4': (0.6, 0.8)}
    assert all(c[k].duration_s == 10800.0 for k in '1234')
    assert [(s.p1_m, s.p2_m, s.duration_s) for s in c['5'].segments] == [
        (0.1, 0.6, 1800.0), (0.3, 0.4, 1800.0), (0.2, 0.8, 1800.0)]
    assert c['B'].overrides['q_nut_w_per_m2'] == 865.2
    assert c['A'].overrides['q_nut_w_per_m2'] == 0.0


def test_machine_round_trips_through_a_mapping():
    m = load_machine()
    again = machine_from_mapping(yaml.safe_load(yaml.safe_dump(machine_to_mapping(m))), 'x')
    assert again == m


def _machine_file(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(default_config('dk1200_x_axis.yaml').read_text())
    edit(data)
    path = tmp_path / 'machine.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('edit, match', [
    (lambda d: d['screw'].update(length_m=-1.8), r'screw\.length_m: -1\.8 m is negative'),
    (lambda d: d['screw'].update(diameter_m=37), r'screw\.diameter_m: 37 m .*given in mm'),
    (lambda d: d['screw'].pop('lead_m'), r'screw\.lead_m: missing key'),
    (lambda d: d['screw'].update(pitch_m=0.01), r"screw: unknown key 'pitch_m'"),
    (lambda d: d.update(colour='red'), r"unknown key 'colour'"),
    (lambda d: d['material'].update(density_kg_per_m3='heavy'),
     r'material\.density_kg_per_m3: expected a number'),
    (lambda d: d['nut'].update(length_m=0.9), r'nut\.length_m: 0\.9 m is longer than the travel'),
    (lambda d: d['screw'].update(travel_m=1.5), r'screw\.travel_m: .*beyond the rear bearing'),
    (lambda d: d['screw'].update(travel_start_m=0.01), r'travel_start_m.*front bearing'),
    (lambda d: d['installation'].update(method='glued'), r"installation.*'glued'"),
    (lambda d: d['boundary'].update(q_nut_w_per_m2=float('nan')), r'q_nut_w_per_m2.*finite'),
    (lambda d: d.pop('boundary'), r'boundary: missing key'),
    (lambda d: d['calibration_box'].update(q_rear_w_per_m2=[1800.0, 1000.0]),
     r'calibration_box\.q_rear_w_per_m2: expected \[low, high\] with 0 <= low < high'),
    (lambda d: d['calibration_box'].update(h_forced_w_per_m2_k=[1.0, 100.0]),
     r'calibration_box\.h_forced_w_per_m2_k: .*within 5\.\.500'),
    (lambda d: d['calibration_box'].update(x9=[0.0, 1.0]), r"calibration_box: unknown key 'x9'"),
])
def test_bad_machine_file_is_refused_naming_file_and_key(tmp_path, edit, match):
    path = _machine_file(tmp_path, edit)
    with pytest.raises(ParameterError, match=match) as err:
        load_machine(path)
    assert str(path) in str(err.value)


def test_missing_and_invalid_yaml_files(tmp_path, monkeypatch):
    with pytest.raises(ParameterError, match='no such file'):
        load_machine(tmp_path / 'nope.yaml')
    # a relative path is the working directory's, and the error says where it looked
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ParameterError, match=re.escape(f'nope.yaml: no such file (looked for '
                                                       f'{tmp_path / "nope.yaml"})')):
        load_machine('nope.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('screw: [1, 2\n')
    with pytest.raises(ParameterError, match=r'bad\.yaml: not valid YAML at line'):
        load_machine(bad)


@pytest.mark.parametrize('load', [load_machine, load_conditions])
@pytest.mark.parametrize('content, match', [
    (b'\xff\xfe', r'm\.yaml: not UTF-8 text \(byte 0\)'),
    (b'', r'm\.yaml: empty file, expected a mapping of keys$'),
    (b'# only a comment\n', r'm\.yaml: empty file, expected a mapping of keys$'),
])
def test_unreadable_or_empty_yaml_files(tmp_path, load, content, match):
    path = tmp_path / 'm.yaml'
    path.write_bytes(content)
    with pytest.raises(ParameterError, match=match):
        load(path)


def test_top_level_that_is_not_a_mapping_names_the_file_once(tmp_path):
    path = tmp_path / 'list.yaml'
    path.write_text('[1, 2]\n')
    with pytest.raises(ParameterError) as err:
        load_machine(path)
    assert str(err.value) == f'{path}: expected a mapping of keys, got [1, 2]'


def _conditions_file(tmp_path: Path, body: str) -> Path:
    path = tmp_path / 'conditions.yaml'
    path.write_text(textwrap.dedent(body))
    return path


@pytest.mark.parametrize('body, match', [
    ("""
     conditions:
       x: {segments: [{p1_m: 0.5, p2_m: 0.2, feed_m_per_min: 5.4, duration_s: 60}]}
     """, r'conditions\.x\.segments\[0\]\.p2_m: a moving segment needs p2_m > p1_m'),
    ("""
     conditions:
       x: {segments: [{p1_m: 0.0, p2_m: 0.2, feed_m_per_min: 5.4, duration_s: -60}]}
     """, r'conditions\.x\.segments\[0\]\.duration_s: -60 s is negative'),
    ("""
     conditions:
       x: {segments: [{p1_m: 0.0, p2_m: 0.2, feed_m_per_min: 5.4}]}
     """, r'conditions\.x\.segments\[0\]\.duration_s: missing key'),
    ("""
     conditions:
       x: {segments: [{p1_m: 0.0, p2_m: 0.2, speed: 5.4, duration_s: 60}]}
     """, r"conditions\.x\.segments\[0\]: unknown key 'speed'"),
    ("""
     conditions:
       x:
         overrides: {q9: 3.0}
         segments: [{p1_m: 0.0, p2_m: 0.2, feed_m_per_min: 5.4, duration_s: 60}]
     """, r"conditions\.x\.overrides: unknown key 'q9'"),
    ("""
     conditions:
       x: {segments: []}
     """, r'conditions\.x\.segments: missing key or empty list'),
    ("""
     condition: {}
     """, r'conditions: missing key'),
    ("""
     conditions: 5
     """, r'conditions: expected a mapping name -> condition, got 5$'),
    ("""
     - conditions
     """, r"expected a mapping with the key conditions, got \['conditions'\]$"),
])
def test_bad_conditions_file_is_refused_naming_file_and_key(tmp_path, body, match):
    path = _conditions_file(tmp_path, body)
    with pytest.raises(ParameterError, match=match) as err:
        load_conditions(path)
    assert str(path) in str(err.value)


def test_condition_beyond_the_travel_is_refused(tmp_path):
    path = _conditions_file(tmp_path, """
        conditions:
          far: {segments: [{p1_m: 0.0, p2_m: 0.9, feed_m_per_min: 5.4, duration_s: 60}]}
        """)
    cond = load_conditions(path)['far']
    with pytest.raises(ParameterError, match=r'far\.segments\[0\]\.p2_m: 0\.9 m is beyond'):
        check_condition(cond, load_machine(), f'{path}: ')


def test_cell_size_is_bounded_in_size_and_in_cell_count():
    assert check_cell_size(0.001, 1.8) == 0.001
    assert check_cell_size(1e-4, 1.8) == 1e-4
    with pytest.raises(ParameterError, match=r'--dx: 1e-06 m is outside the plausible range '
                       r'0\.0001\.\.0\.2 m \(cell size of the FDM grid\)'):
        check_cell_size(1e-6, 1.8, '--dx')
    with pytest.raises(ParameterError, match='was it given in mm'):
        check_cell_size(5.0, 1.8)
    with pytest.raises(ParameterError, match=rf'dx_m: 0\.0001 m cuts the 15 m screw into '
                       rf'150000 cells, more than {MAX_CELLS} .*use at least 0\.00015 m'):
        check_cell_size(1e-4, 15.0)


def test_overrides_replace_boundary_values():
    m = load_machine()
    b = load_conditions()['B'].apply(m).boundary
    assert (b.q_front_w_per_m2, b.q_rear_w_per_m2, b.q_nut_w_per_m2,
            b.h_forced_w_per_m2_k) == (1332.5, 1200.0, 865.2, 70.0)
    with pytest.raises(ParameterError, match='negative'):
        m.with_boundary(q_nut_w_per_m2=-5.0)


def test_the_calibration_box_comes_from_the_machine_file(tmp_path):
    from ballscrew_thermal.core import calibration as cal
    m = load_machine()
    assert cal.calibration_box(m) == ((1500.0, 2500.0), (1000.0, 1800.0), (400.0, 1000.0),
                                      (50.0, 100.0))
    data = yaml.safe_load(default_config('dk1200_x_axis.yaml').read_text())
    data['calibration_box'] = {'q_rear_w_per_m2': [500.0, 1800.0]}
    path = tmp_path / 'wide.yaml'
    path.write_text(yaml.safe_dump(data))
    box = cal.calibration_box(load_machine(path))
    assert box[1] == (500.0, 1800.0) and box[0] == (1500.0, 2500.0)
    # widened: 0.2x..5x of the machine file's values, and never narrower than the box
    wide = cal.widened_box(m)
    assert wide[1] == pytest.approx((0.2 * 1027.3, 5.0 * 1027.3))
    assert wide[3] == pytest.approx((max(10.0, 0.2 * 67.2), min(400.0, 5.0 * 67.2)))


@pytest.mark.parametrize('effects, message', [
    ({'sensor_lag': {'tau_s': 5.0, 'gain': 0.5}},
     r'effects\.sensor_lag\.tau_s = 5 is outside the plausible 10\.\.7200'),
    ({'warp_drive': {}}, r'effects\.warp_drive: unknown effect'),
    ({'motor_heat': {'power_w': 5.0}}, r'effects\.motor_heat\.tau_s: missing parameter')])
def test_machine_file_effects_are_checked_at_load_naming_the_file(tmp_path, effects, message):
    """A model.yaml's effects get the loop's bounds and names at load, not first at use."""
    data = yaml.safe_load(default_config('dk1200_x_axis.yaml').read_text())
    path = tmp_path / 'model.yaml'
    path.write_text(yaml.safe_dump({**data, 'effects': effects}))
    with pytest.raises(ParameterError, match=re.escape(str(path)) + '.*' + message):
        load_machine(path)


def test_shipped_config_files_are_package_data(tmp_path, monkeypatch):
    """The shipped files are found beside the package's modules, from any working directory."""
    import ballscrew_thermal
    monkeypatch.chdir(tmp_path)
    root = shipped_config_dir()
    assert root == Path(ballscrew_thermal.__file__).parent / 'config'
    assert default_config('dk1200_x_axis.yaml') == root / 'dk1200_x_axis.yaml'
    assert (default_config('paper_measured') / 'cond2' / 'dataset.yaml').is_file()
    assert load_machine().screw.travel_m > 0.0 and '2' in load_conditions()
    with pytest.raises(ParameterError, match=re.escape(
            f'nope.yaml: no such file shipped with ballscrew_thermal (looked in {root})')):
        default_config('nope.yaml')
