"""Controls -> Commands on a real viser server (no browser): refusal, revert, sync, gate."""

from __future__ import annotations

import math

import pytest

from app.console.panels import ControlPanel
from app.console.specs import PARAMS
from app.upper.messages import Snapshot


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


@pytest.fixture(scope="module")
def server():
    import viser

    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


@pytest.fixture
def panel(server):
    server.gui.reset()
    sent = []
    clock = Clock()
    locked = set()
    p = ControlPanel(server, sent.append, authorised=lambda cid: cid not in locked, clock=clock)
    p.sent, p.test_clock, p.locked = sent, clock, locked
    return p


def client_sets(panel, name, value, client_id=1):
    """What viser does on a client update: store the cast value, then call back."""
    panel.widgets[name]._impl.value = value
    return panel.receive(name, value, client_id)


def _params(**values):
    return tuple(sorted(values.items()))


def test_a_valid_value_becomes_one_command(panel):
    cmd = panel.receive("admittance.beta", 1.5, client_id=7)
    assert panel.sent == [cmd]
    assert cmd.kind == "admittance" and dict(cmd.args) == {"beta": 1.5} and cmd.client == "viser-7"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 2.0, 1.0, 5.0, -3.0, "1.5", None])
def test_a_crafted_beta_is_refused_and_the_widget_reverts(panel, bad):
    widget = panel.widgets["admittance.beta"]
    if isinstance(bad, float):  # viser casts a client value to float, stores it, calls back
        widget._impl.value = bad
    assert panel.receive("admittance.beta", bad, client_id=3) is None
    assert panel.sent == []
    assert "beta" in panel.last_refusal
    panel.test_clock.now += panel.revert_delay
    panel.sync(Snapshot())
    assert widget.value == pytest.approx(1.2)  # the runtime's (default) value again


def test_typing_through_an_invalid_prefix_is_not_snapped_back(panel):
    """Typing 1.45 sends 1 (refused), then 1.4 and 1.45: the box must not revert meanwhile."""
    assert client_sets(panel, "admittance.beta", 1.0) is None
    panel.test_clock.now += 0.1
    panel.sync(Snapshot())
    assert panel.widgets["admittance.beta"].value == 1.0  # not reverted yet
    assert client_sets(panel, "admittance.beta", 1.4) is not None
    assert client_sets(panel, "admittance.beta", 1.45) is not None
    panel.test_clock.now += 5.0 * panel.revert_delay
    panel.sync(Snapshot(params=_params(**{"admittance.beta": 1.45})))
    assert panel.widgets["admittance.beta"].value == pytest.approx(1.45)
    assert [dict(c.args)["beta"] for c in panel.sent] == [1.4, 1.45]


def test_every_parameter_widget_refuses_nan(panel):
    for name, (spec, _part) in panel._widget_param.items():
        if spec.shape in ("scalar",):
            bad = math.nan
        elif spec.shape == "axes":
            bad = (math.nan, 0.0, 0.0)
        elif spec.shape == "choice":
            bad = "no-such-choice"
        else:
            continue  # checkboxes: viser casts anything to bool
        before = panel.refusals
        assert panel.receive(name, bad, client_id=1) is None, name
        assert panel.refusals == before + 1, name
    assert panel.sent == []


def test_python_side_updates_never_echo(panel):
    panel.widgets["admittance.gamma"].value = 0.5  # fires on_update with client_id None
    assert panel.sent == []
    assert panel.receive("admittance.gamma", 0.5, client_id=None) is None


def test_axes_widget_sends_the_full_six_vector(panel):
    cmd = panel.receive("admittance.M_D/1", (1.0, 2.0, 3.0), client_id=2)
    assert dict(cmd.args)["M_D"] == (5.0, 5.0, 5.0, 1.0, 2.0, 3.0)
    cmd = panel.receive("admittance.mask/1", True, client_id=2)
    assert dict(cmd.args)["mask"] == (True,) * 6


def test_inertia_bounds_use_the_pending_other_bound(panel):
    assert panel.receive("arsmc.m_max", 20.0, client_id=1) is not None
    assert panel.receive("arsmc.m_min", 30.0, client_id=1) is None  # above the new max
    assert "below max" in panel.last_refusal


def test_widgets_show_the_runtime_values_from_the_snapshot(panel):
    snap = Snapshot(params=_params(**{"admittance.beta": 1.7, "filter.cutoff_hz": 25.0}))
    panel.sync(snap)
    assert panel.widgets["admittance.beta"].value == pytest.approx(1.7)
    assert panel.widgets["filter.cutoff_hz"].value == pytest.approx(25.0)
    assert panel.sent == []  # showing a value is not a command


def test_pending_value_is_kept_until_applied_or_timed_out(panel):
    client_sets(panel, "admittance.beta", 1.4)
    old = Snapshot(params=_params(**{"admittance.beta": 1.2}))
    panel.sync(old)  # not applied yet: the widget keeps the operator's value
    assert panel.widgets["admittance.beta"].value == pytest.approx(1.4)
    panel.test_clock.now = 5.0  # the runtime never reported it: it refused it
    panel.sync(old)
    assert panel.widgets["admittance.beta"].value == pytest.approx(1.2)
    assert "admittance.beta" not in panel.pending
    client_sets(panel, "admittance.beta", 1.6)
    panel.sync(Snapshot(params=_params(**{"admittance.beta": 1.6})))
    assert "admittance.beta" not in panel.pending


def test_locked_clients_may_not_steer(panel):
    panel.locked.add(9)
    assert panel.receive("admittance.beta", 1.5, client_id=9) is None
    assert panel.press("run", 9, lambda c: None) is None
    assert panel.sent == [] and "token" in panel.last_refusal


def test_inject_fields_are_checked_against_the_injection_limits(panel):
    lim = panel.limits
    assert panel.receive("inject.force/0", lim.max_force + 1, client_id=1) is None
    assert panel.receive("inject.torque/1", math.nan, client_id=1) is None
    assert panel.receive("inject.duration", 0.0, client_id=1) is None
    assert panel.receive("inject.profile", "square", client_id=1) is None
    assert panel.receive("step.ticks", 2.5, client_id=1) is None
    assert panel.refusals == 5
    panel.receive("inject.force/0", 20.0, client_id=1)
    panel.receive("inject.profile", "pulse", client_id=1)
    cmd = panel.press("inject", 1, panel._inject_command)
    assert cmd.kind == "inject" and dict(cmd.args)["wrench"] == (20.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert dict(cmd.args)["profile"] == "pulse" and dict(cmd.args)["duration"] == 0.5


def test_every_parameter_has_a_widget(panel):
    keys = {spec.key for spec, _ in panel._widget_param.values()}
    assert keys == {p.key for p in PARAMS}


def test_wrench_sliders_push_live_with_the_hold_profile_only(panel):
    assert panel.receive("inject.force/2", 15.0, client_id=1) is None  # "step": on Apply
    panel.receive("inject.profile", "hold", client_id=1)
    cmd = panel.receive("inject.torque/0", -2.5, client_id=1)
    assert panel.sent == [cmd] and dict(cmd.args)["profile"] == "step"  # applied, kept
    assert dict(cmd.args)["wrench"] == (0.0, 0.0, 15.0, -2.5, 0.0, 0.0)
    assert panel.receive("inject.torque/0", 1e9, client_id=1) is None  # beyond the limit
    assert len(panel.sent) == 1 and panel.local["inject.torque"] == (-2.5, 0.0, 0.0)


def test_tuned_axis_sliders_set_one_axis_of_a_gain(panel):
    k_dc = panel.widgets["admittance.K_Dc/tuned"]
    assert k_dc.label == "K_Dc X [N*s^g/mm]" and k_dc.max == 1000.0
    cmd = panel.receive("admittance.K_Dc/tuned", 7.5, client_id=1)
    assert dict(cmd.args)["K_Dc"] == (7.5, 5.0, 5.0, 10.0, 10.0, 10.0)
    panel.set_tuned_axis(4)
    assert k_dc.label == "K_Dc RY [N*m*s^g/deg]" and k_dc.value == 10.0
    cmd = panel.receive("admittance.K_Dc/tuned", 12.0, client_id=1)
    assert dict(cmd.args)["K_Dc"] == (7.5, 5.0, 5.0, 10.0, 12.0, 10.0)  # the pending X kept
    assert panel.receive("admittance.K_Pc/tuned", -1.0, client_id=1) is None
    with pytest.raises(ValueError):
        panel.set_tuned_axis(6)
