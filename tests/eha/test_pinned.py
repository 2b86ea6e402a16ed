"""The integrator's step sequence is part of a version: stored jobs are reused by config hash
and package version, so a change of the steps (not of their speed) must bump ``eha.__version__``.

The values below are the SSEs and step counts of eha 0.4.0 at seeded random gains, for every
solver method (0.3.0 made ``auto`` the default and takes the LU's reciprocal pivots, 0.4.0 made
``expm`` the default with the same steps for each method); a rewrite
that keeps the arithmetic (the RODAS stages as a loop, one site per right-hand side) keeps
them to the last digits. The tolerance is far below a solver-tolerance effect (1e-6 and up)
and above last-bit differences between maths libraries.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import eha

PINNED_VERSION = "0.4.0"
#: seeded gain sets (c1, c2, Q, K)
MSMC_GAINS = [[625.095466604667, 8972.138009695755, 77568.56902451935, 225.20718999059187],
              [300.16628491122543, 8735.534453962618, 526.5304565574725, 821.2284183827662],
              [797.0694287520462, 4679.3495284372075, 30303.24268193135, 278.4256121007733],
              [254.8695876541246, 4450.763058826466, 50454.82589579533, 553.4973520744925]]
CSMC_GAINS = [[99550.02834343926, 792.6619192137531, 622179.2294411627, 988.9601476818849],
              [21530.869823559897, 160.21203385784455, 612539.6042730308, 43.94200796138337],
              [3568.027877359614, 514.8888202713703, 466206.0253252891, 917.1677731928522],
              [62922.62544910104, 514.1176465995138, 496873.4353935043, 247.51492202733084]]
#: (controller, sampled?, solver.method, gain sets, SSE cm^2, steps attempted); a sampled-data
#: controller's runs do not depend on the method
PINNED = [
    ('msmc', False, 'auto', MSMC_GAINS,
              [74.4918517534528, 169.12486033996788, 138.732348268766, 317.5735744522441], [1650, 1522, 1385, 1943]),
    ('msmc', False, 'rodas', MSMC_GAINS,
              [74.49181526565255, 169.1249392932934, 138.73220417334161, 317.5697520682043], [1675, 1508, 1397, 1898]),
    ('msmc', True, 'auto', MSMC_GAINS[:2],
              [85.81294851774199, 210.3683321041811], [39509, 10148]),
    ('csmc', False, 'auto', CSMC_GAINS,
              [2347.2508565337853, 91131.57669483163, 1268837.6396961324, 14529.072868878236], [1453, 1256, 4197, 1507]),
    ('csmc', False, 'rodas', CSMC_GAINS,
              [2347.250781212587, 91131.56890982622, 1268838.1157296612, 14529.222484626433], [1358, 1316, 4195, 1432]),
    # expm, added under 0.3.0 (no stored job ran it before): auto with exact steps
    ('msmc', False, 'expm', MSMC_GAINS,
              [74.49212411303354, 169.1255905949697, 138.732243891325, 317.57545658473225], [8624, 8430, 8374, 8991]),
    ('csmc', False, 'expm', CSMC_GAINS,
              [2347.2507403296972, 91131.35174933865, 1268838.3852277219, 14529.07948565578], [8297, 8586, 11189, 8655]),
    ('csmc', True, 'auto', CSMC_GAINS[:2],
              [2348.3171035930836, 92176.606586501], [10014, 10060]),
]


@pytest.mark.parametrize(("name", "sampled", "method", "gains", "sse", "steps"), PINNED,
                         ids=[f"{p[0]}-{'sampled' if p[1] else p[2]}" for p in PINNED])
def test_the_step_sequence_is_that_of_its_version(name, sampled, method, gains, sse, steps):
    assert eha.__version__ == PINNED_VERSION, f"pinned for eha {PINNED_VERSION}: re-pin for {eha.__version__}"
    controller = eha.make_controller(name)
    if sampled:
        controller = dataclasses.replace(controller, sample_time=1e-3)
    batch = eha.sse_batch(eha.Scenario(solver=eha.SolverSettings(method=method)), controller, np.array(gains))
    assert batch.n_steps.tolist() == steps, "the step sequence changed: bump eha.__version__ and re-pin"
    np.testing.assert_allclose(batch.sse, sse, rtol=1e-11, atol=0)
