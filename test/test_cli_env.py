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

"""What the command line sets in its own process before the commands load numpy."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from ballscrew_thermal import cli

RUN = """
import os, sys
from ballscrew_thermal import cli
before = 'numpy' in sys.modules
try:
    cli.main(['simulate', '--help'])
except SystemExit:
    pass
print(before, 'numpy' in sys.modules, *(os.environ.get(v) for v in cli.BLAS_THREADS))
"""


@pytest.mark.parametrize('given', [None, '2'])
def test_blas_runs_in_one_thread_unless_the_user_says_otherwise(given):  # noqa: ANN001
    env = {k: v for k, v in os.environ.items() if k not in cli.BLAS_THREADS}
    if given is not None:
        env['OPENBLAS_NUM_THREADS'] = given
    out = subprocess.run([sys.executable, '-c', RUN], env=env, capture_output=True,
                         text=True, check=True, timeout=120).stdout.split()[-5:]
    # (the last line, after the help) numpy is first imported by the commands, after the
    # thread counts are set
    assert out[:2] == ['False', 'True']
    assert out[2:] == [given or '1', '1', '1']
