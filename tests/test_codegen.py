"""Code generation: a second process loads the cached library; no compiler falls back to the VM."""

import os
import subprocess
import sys

SCRIPT = """
import numpy as np
from dynamics.model import model
from dynamics.params import DESIGNS, TABLE2
m = model(DESIGNS["paper-W3"])
print(m.compiled, float(np.trace(np.array(m.mass_matrix([0.05, 0, 0.2, 0, 0, 0], TABLE2.vector())))))
"""


def run(**env):
    return subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          env={**os.environ, **env})


def test_second_process_reuses_the_cache(compiled):
    # The session fixture compiled (or loaded) the library; a new process must not compile again.
    r = run()
    assert r.returncode == 0, r.stderr
    assert "compiling" not in r.stderr
    flag, trace = r.stdout.split()
    assert flag == "True" and abs(float(trace) - 1312.811811) < 1e-6


def test_no_compiler_falls_back_to_the_vm_with_one_warning():
    r = run(RPRS_NO_COMPILE="1")
    assert r.returncode == 0, r.stderr
    flag, trace = r.stdout.split()
    assert flag == "False" and abs(float(trace) - 1312.811811) < 1e-6
    assert sum("virtual machine" in line for line in r.stderr.splitlines()) == 1
