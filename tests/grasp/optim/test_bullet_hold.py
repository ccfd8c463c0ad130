"""Physics check: the optimised forces hold the seed's 0.51 kg object in PyBullet, less does not.

The optimum of the force problem sits on the friction cones' boundary (the smallest squeeze
that holds), so the object must stay put for 5 s with the optimised normal forces and fall
with 10 % less. This is the seed's success criterion with the hand reduced to its contacts.
"""

from __future__ import annotations

import numpy as np
import pytest

from sparsectl.plugins.grasp.optim.bullet_hold import hold_test
from sparsectl.plugins.grasp.optim.grasp_force import (
    BIONIC_ARM_REFERENCE_GRASP,
    bionic_arm_reference_problem,
    gravity_wrench,
)

G3 = BIONIC_ARM_REFERENCE_GRASP


@pytest.fixture(scope="module")
def optimum():
    res = bionic_arm_reference_problem("socp").solve(gravity_wrench(G3["mass"]))
    assert res.ok
    return res


def test_optimised_forces_hold_the_object_for_5_s(optimum):
    # 2 % above the optimum: Bullet's contacts are soft, exactly at the cone they creep
    out = hold_test(
        G3["points"], G3["normals"], 1.02 * optimum.forces_local[:, 2], G3["mass"], G3["mu"]
    )
    assert out["held"], out
    assert out["max_slip_m"] < 0.5e-3 and out["duration_s"] == 5.0
    # the anchored thumb presses back with what the optimiser asked of it
    np.testing.assert_allclose(
        out["measured_normal_forces_N"], 1.02 * optimum.forces_local[:, 2], rtol=0.02
    )


def test_ten_percent_less_squeeze_drops_the_object(optimum):
    out = hold_test(
        G3["points"], G3["normals"], 0.9 * optimum.forces_local[:, 2], G3["mass"], G3["mu"]
    )
    assert not out["held"] and out["max_slip_m"] > 0.01


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="normal_forces must be finite and >= 0"):
        hold_test(G3["points"], G3["normals"], [1.0, -1.0, 1.0], 0.51, 0.8)
    with pytest.raises(ValueError, match="anchor must index a contact"):
        hold_test(G3["points"], G3["normals"], [1.0, 1.0, 1.0], 0.51, 0.8, anchor=3)
