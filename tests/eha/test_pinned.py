"""The integrator's step sequence is part of a version: stored jobs are reused by config hash
and package version, so a change of the steps (not of their speed) must bump ``eha.__version__``.

The values below are the SSEs and step counts of eha 0.2.0 at seeded random gains; a rewrite
that keeps the arithmetic (the RODAS stages as a loop, one site per right-hand side) keeps
them to the last digits. The tolerance is far below a solver-tolerance effect (1e-6 and up)
and above last-bit differences between maths libraries.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import eha

PINNED_VERSION = "0.2.0"
#: (controller, sampled?, seeded gain sets (c1, c2, Q, K), SSE cm^2, steps attempted)
PINNED = [
    ("msmc", False, [[625.095466604667, 8972.138009695755, 77568.56902451935, 225.20718999059187],
                     [300.16628491122543, 8735.534453962618, 526.5304565574725, 821.2284183827662],
                     [797.0694287520462, 4679.3495284372075, 30303.24268193135, 278.4256121007733],
                     [254.8695876541246, 4450.763058826466, 50454.82589579533, 553.4973520744925]],
     [74.49189394901633, 169.1278720565032, 138.7322081729612, 317.5691044918755], [1668, 1507, 1398, 1911]),
    ("msmc", True, [[625.095466604667, 8972.138009695755, 77568.56902451935, 225.20718999059187],
                    [300.16628491122543, 8735.534453962618, 526.5304565574725, 821.2284183827662]],
     [85.81294851774199, 210.3683321041811], [39509, 10148]),
    ("csmc", False, [[99550.02834343926, 792.6619192137531, 622179.2294411627, 988.9601476818849],
                     [21530.869823559897, 160.21203385784455, 612539.6042730308, 43.94200796138337],
                     [3568.027877359614, 514.8888202713703, 466206.0253252891, 917.1677731928522],
                     [62922.62544910104, 514.1176465995138, 496873.4353935043, 247.51492202733084]],
     [2347.250981114375, 91131.5468686617, 1268838.0897280232, 14529.258974979648], [1352, 1289, 4157, 1423]),
    ("csmc", True, [[99550.02834343926, 792.6619192137531, 622179.2294411627, 988.9601476818849],
                    [21530.869823559897, 160.21203385784455, 612539.6042730308, 43.94200796138337]],
     [2348.3171035930836, 92176.606586501], [10014, 10060]),
]


@pytest.mark.parametrize(("name", "sampled", "gains", "sse", "steps"), PINNED,
                         ids=[f"{p[0]}-{'sampled' if p[1] else 'continuous'}" for p in PINNED])
def test_the_step_sequence_is_that_of_its_version(name, sampled, gains, sse, steps):
    assert eha.__version__ == PINNED_VERSION, f"pinned for eha {PINNED_VERSION}: re-pin for {eha.__version__}"
    controller = eha.make_controller(name)
    if sampled:
        controller = dataclasses.replace(controller, sample_time=1e-3)
    batch = eha.sse_batch(eha.Scenario(), controller, np.array(gains))
    assert batch.n_steps.tolist() == steps, "the step sequence changed: bump eha.__version__ and re-pin"
    np.testing.assert_allclose(batch.sse, sse, rtol=1e-11, atol=0)
