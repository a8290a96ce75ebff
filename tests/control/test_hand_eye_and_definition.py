"""Hand-eye coordination (C2), image definition (C3) and the sharpness measure."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from scenario_helpers import scenario_dict, static_instrument
from scopepilot.control.definition import DefinitionParams, FocusSearch, definition_rate, sharpness_step
from scopepilot.control.hand_eye import HandEyeParams, coordination_rate, roll_error, roll_rate
from scopepilot.sim.loop import ClosedLoopSimulator
from scopepilot.sim.scenario import scenario_from_dict
from scopepilot.vision.sharpness import blur_sigma, defocus_blur, laplacian_variance

HE = HandEyeParams(k_beta=2.0, omega_max=1.0, beta_0=0.02)


@given(st.floats(-math.pi, math.pi))
def test_coordination_is_negative_feedback_saturated_with_a_dead_band(beta):
    w = coordination_rate(beta, HE)
    assert abs(w) <= HE.omega_max
    if abs(beta) <= HE.beta_0:
        assert w == 0.0
    else:
        assert w * beta > 0  # ω_coor has β's sign, so β̇ = −η·ω_coor shrinks |β|
    psi = beta - math.pi / 2
    assert roll_rate(psi, -math.pi / 2, HE) * roll_error(psi, -math.pi / 2) <= 0


def test_roll_error_wraps():
    assert roll_error(math.pi - 0.1, -math.pi + 0.1) == pytest.approx(-0.2)


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(-math.pi + 0.01, math.pi - 0.01), st.floats(-0.01, 0.01), st.floats(-0.01, 0.01))
def test_theorem_c2_roll_error_enters_the_dead_band_and_stays(delta, dx, dy):
    printed = np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1.0]])
    rolled = (printed @ _rz(delta)).tolist()  # start rolled by δ about +z_EEF
    ctrl = {"kind": "aehr", "hand_eye": HE.model_dump(), "definition": {"enabled": False}}
    d = scenario_dict(initial_flange_pose={"rotation": rolled, "translation": [0.25, -0.25, 0.05]},
                      controller=ctrl, duration=5.0,
                      instruments=[static_instrument("tip", [0.25 + dx, -0.25 + dy, -0.21])])
    res = ClosedLoopSimulator(scenario_from_dict(d)).run()
    beta = np.abs(res.timeseries["roll_error"])
    assert beta[0] == pytest.approx(abs(delta), abs=1e-9)
    inside = np.flatnonzero(beta <= HE.beta_0 + 1e-9)
    assert inside.size, "β never entered the dead band"
    assert np.all(beta[inside[0]:] <= HE.beta_0 + 1e-9), "β left the dead band"
    assert np.all(np.diff(beta[: inside[0] + 1]) <= 1e-12), "|β| grew outside the dead band"


def test_definition_rate_signs():
    p = DefinitionParams(d_foc=0.08, eta_0=0.1)
    assert definition_rate(0.05, p, 0.2) == 0.2  # too close: increase d_obj
    assert definition_rate(0.12, p, 0.2) == -0.2  # too far
    assert definition_rate(0.085, p, 0.2) == 0.0


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(0.045, 0.15), st.floats(-0.015, 0.015), st.floats(-0.015, 0.015))
def test_theorem_c3_object_distance_enters_the_focus_band_while_tracking(depth, dx, dy):
    eta_0 = 0.15
    ctrl = {"kind": "aehr", "definition": {"d_foc": 0.08, "eta_0": eta_0},
            "safe_band": {"d_safe_min": 0.03, "d_safe_max": 0.17}, "hand_eye": {"mode": "b4"}}
    lens_z = -0.061 - 0.089  # the IV-C lens
    d = scenario_dict(controller=ctrl, duration=1.5,
                      instruments=[static_instrument("tip", [0.25 + dx, -0.25 + dy, lens_z - depth])])
    res = ClosedLoopSimulator(scenario_from_dict(d)).run()
    eta = np.abs(res.timeseries["d_obj"] - 0.08) / 0.08
    inside = np.flatnonzero(eta <= eta_0 + 1e-9)
    assert inside.size and res.timeseries["t"][inside[0]] < 1.0
    assert np.all(eta[inside[0]:] <= eta_0 * 1.02), "d_obj left the focus band while tracking"


def _texture(seed=0):
    """Tissue-like texture with detail at several scales (so blur removes it gradually)."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.zeros((240, 320))
    for sigma, weight in ((0.7, 1.0), (2.0, 2.0), (5.0, 3.0)):
        img += weight * cv2.GaussianBlur(rng.random((240, 320)), (0, 0), sigma)
    img = (255 * (img - img.min()) / (img.max() - img.min())).astype(np.uint8)
    return np.dstack([img, np.roll(img, 7, axis=1), np.roll(img, 13, axis=0)])


def test_sharpness_peaks_at_the_focus_distance_on_blurred_images():
    base = _texture()
    d_foc = 0.08
    distances = np.linspace(0.04, 0.16, 25)
    s = [laplacian_variance(defocus_blur(base, d, d_foc, strength=1.0), roi=(60, 40, 200, 160)) for d in distances]
    assert distances[int(np.argmax(s))] == pytest.approx(d_foc, abs=0.006)
    k = int(np.argmin(np.abs(distances - d_foc)))
    # unimodal around d_foc while above the 8-bit noise floor
    near = slice(k - 4, k + 5)
    assert np.all(np.diff(s[k - 4: k + 1]) > 0) and np.all(np.diff(s[k: k + 5]) < 0), s[near]
    assert s[k] > 2 * max(s[k - 2], s[k + 2])
    # blur grows monotonically with |1/d − 1/d_foc|
    sig = [blur_sigma(d, d_foc, 1.0) for d in distances]
    order = np.argsort(np.abs(1 / distances - 1 / d_foc))
    assert np.all(np.diff(np.array(sig)[order]) >= 0)


def test_sharpness_climbing_finds_focus_without_depth():
    base = _texture(1)
    d_foc, d = 0.08, 0.095  # start out of focus (η_q = 0.19); depth is never given to the law
    params = DefinitionParams(mode="sharpness", d_foc=d_foc)
    state, dt = FocusSearch(), 0.01
    for _ in range(600):
        s = laplacian_variance(defocus_blur(base, d, d_foc, 1.0))
        lam, state = sharpness_step(s, state, params, v_max=0.05)
        d += lam * dt  # λ_def is a rate of d_obj
    assert state.locked_at > 0, "the search never locked"
    assert d == pytest.approx(d_foc, abs=0.005)
    # the scene changes (the tissue moves 12 mm away): the search starts again and finds focus again
    d += 0.012
    for _ in range(600):
        s = laplacian_variance(defocus_blur(base, d, d_foc, 1.0))
        lam, state = sharpness_step(s, state, params, v_max=0.05)
        d += lam * dt
    assert d == pytest.approx(d_foc, abs=0.005)


def test_sharpness_rejects_an_empty_region():
    with pytest.raises(ValueError, match="outside"):
        laplacian_variance(_texture(), roi=(400, 400, 10, 10))
