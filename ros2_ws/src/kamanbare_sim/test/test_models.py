"""Battery, potentiometer, micro switches, claw logic and environment field (all ROS-free)."""

import numpy as np
import pytest

from kamanbare_sim.battery import Battery, BatteryParams
from kamanbare_sim.claw import ClawGrip, ClawParams, GripState, grip_load, load_ratio
from kamanbare_sim.environment import EnvField, EnvParams
from kamanbare_sim.sensors import MicroSwitches, Potentiometers

# --- battery ------------------------------------------------------------------------------------


def test_battery_ocv_falls_with_charge_and_load_drops_voltage():
    full, half, empty = Battery(charge=1.0), Battery(charge=0.5), Battery(charge=0.0)
    assert full.ocv() == pytest.approx(12.6)
    assert empty.ocv() == pytest.approx(9.0)
    assert full.ocv() > half.ocv() > empty.ocv()
    b = Battery(BatteryParams(internal_resistance=0.1, idle_current=0.0), charge=1.0)
    assert b.step(5.0, 0.001) == pytest.approx(12.6 - 0.5, abs=1e-3)


def test_battery_discharges_by_coulomb_counting_and_reports_low():
    b = Battery(BatteryParams(capacity_ah=1.0, idle_current=0.0), charge=0.5)
    for _ in range(360):
        b.step(1.0, 1.0)                     # 1 A for 360 s = 0.1 Ah
    assert b.soc == pytest.approx(0.4)
    low = Battery(charge=0.02)
    low.step(2.0, 0.01)
    assert low.low and low.empty
    assert not Battery(charge=0.9).low
    with pytest.raises(ValueError):
        Battery(charge=1.5)


# --- potentiometers -------------------------------------------------------------------------------


def test_pot_quantises_to_the_adc_lsb():
    pot = Potentiometers(3, noise_std=0.0, adc_bits=8, span=2.0)
    lsb = 2.0 / 255
    r = pot.read([0.0, 0.1234, 5.0])
    assert np.allclose(np.round((r + 1.0) / lsb), (r + 1.0) / lsb)        # on the ADC grid
    assert abs(r[1] - 0.1234) <= lsb / 2 + 1e-12
    assert r[2] == pytest.approx(1.0)                                       # clipped at the span end


def test_pot_noise_has_the_configured_spread():
    pot = Potentiometers(1, noise_std=0.01, adc_bits=16, rng=np.random.default_rng(1))
    r = np.array([pot.read([0.3])[0] for _ in range(4000)])
    assert r.mean() == pytest.approx(0.3, abs=0.001)
    assert r.std() == pytest.approx(0.01, rel=0.1)


# --- micro switches ------------------------------------------------------------------------------


def test_switches_close_at_both_ends_and_block_only_further_drive():
    sw = MicroSwitches([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], tolerance=0.01)
    s = sw.state([-1.0, 0.2, 0.995])
    assert list(s) == [-1.0, 0.0, 1.0]
    assert list(sw.gate([-0.5, -0.5, 0.5], s)) == [0.0, -0.5, 0.0]      # into a closed switch: cut
    assert list(sw.gate([0.5, 0.5, -0.5], s)) == [0.5, 0.5, -0.5]       # away from it: allowed


# --- claw logic ----------------------------------------------------------------------------------


def test_claw_grips_bark_only_in_contact_when_driven_closed():
    c = ClawGrip(ClawParams(reach=0.0005))
    assert c.update(0.8, +1.0, 0.0) is None              # opening: no grip
    assert c.update(0.8, 0.0, 0.0) is None               # not driven: no grip
    assert c.update(0.6, -1.0, 0.002) is None            # a 2 mm gap: no contact, no grip
    assert c.update(0.5, -1.0, None) is None             # no bark at all
    assert c.update(0.01, -1.0, 0.0) is None             # shut: nothing left to grip with
    assert c.update(0.08, -1.0, 0.0) is None             # nearly shut: the tip slides, it digs into nothing
    assert c.state == GripState.FREE
    assert c.update(0.7, -1.0, 0.0003) == 'grip'
    assert c.state == GripState.GRIPPING


def test_claw_opening_releases_and_overload_or_drag_slips():
    c = ClawGrip(ClawParams(slip_distance=0.01, rearm_angle=0.5))
    c.update(0.7, -1.0, 0.0)
    assert c.update(0.7, 0.0, anchor_separation=0.005) is None    # held
    assert c.update(0.7, 1.0) == 'release'
    c.update(0.7, -1.0, 0.0)
    assert c.update(0.7, -1.0, anchor_separation=0.02) == 'slip'
    assert c.state == GripState.SLIPPED and c.slips == 1
    assert c.update(0.2, -1.0, 0.0) is None                      # no re-grip until reopened
    c.update(0.6, 1.0)
    assert c.state == GripState.FREE
    c.update(0.7, -1.0, 0.0)
    assert c.update(0.7, -1.0, overloaded=True) == 'slip' and c.slips == 2
    with pytest.raises(ValueError):
        ClawGrip(ClawParams(closed_angle=0.6, rearm_angle=0.5))
    with pytest.raises(ValueError, match='pull_force'):
        ClawGrip(ClawParams(pull_force=0.0))


def test_grip_limit_is_on_the_force_vector_with_lower_pull_off():
    p = ClawParams()
    assert p.pull_force < p.shear_force
    n = (1.0, 0.0, 0.0)                                          # outward normal of a wall
    shear, pull = grip_load((0.0, 3.0, -4.0), n)                 # along the bark only
    assert (shear, pull) == pytest.approx((5.0, 0.0))
    shear, pull = grip_load((-7.0, 0.0, 0.0), n)                 # the bark holding the foot against a pull
    assert (shear, pull) == pytest.approx((0.0, 7.0))
    assert grip_load((7.0, 0.0, 0.0), n)[1] == pytest.approx(-7.0)   # a push into the bark
    assert load_ratio(p.shear_force, 0.0, p) == pytest.approx(1.0)
    assert load_ratio(0.0, p.pull_force, p) == pytest.approx(1.0)
    assert load_ratio(0.0, -1000.0, p) == 0.0                    # pushing never loosens the claw
    # the magnitude counts: a load at 0.8 of both limits at once is beyond the limit surface
    assert load_ratio(0.8 * p.shear_force, 0.8 * p.pull_force, p) > 1.0
    # every axis of a per-axis limit at 0.9 would hold; the vector (|f| = 1.56 limits) does not
    f = 0.9 * p.shear_force
    assert load_ratio(*grip_load((0.0, f, f), n), p) > 1.0
    assert ClawParams(hold_force=30.0).shear_force == 30.0
    assert ClawParams(hold_force=30.0).pull_force == pytest.approx(30.0 * p.pull_force / p.shear_force)
    both = ClawParams(hold_force=30.0, shear_force=70.0, pull_force=45.0)      # explicit limits win
    assert (both.shear_force, both.pull_force) == (70.0, 45.0)
    assert ClawParams(hold_force=30.0, pull_force=45.0).shear_force == 30.0


# --- environment -----------------------------------------------------------------------------------


def test_environment_varies_with_height_and_time():
    f = EnvField(EnvParams(start_hour=12.0))
    assert f.illuminance(15.0, 0) > 10 * f.illuminance(0.0, 0)        # canopy shades the ground
    assert f.temperature(10.0, 0) > f.temperature(0.0, 0)              # sunlit crown warmer
    assert f.humidity(10.0, 0) < f.humidity(0.0, 0)
    night = 12 * 3600.0                                                # midnight
    assert f.illuminance(15.0, night) == pytest.approx(EnvParams().e_night)
    assert f.temperature(0.0, 3 * 3600) > f.temperature(0.0, night)   # 15 h warmer than 0 h
    for h in (0.0, 5.0, 30.0):
        for t in (0.0, 3e4, 9e4):
            assert 0.0 <= f.humidity(h, t) <= 1.0


def test_environment_noise_is_seeded_and_bounded():
    a = EnvField(rng=np.random.default_rng(3)).sample(2.0, 10.0)
    b = EnvField(rng=np.random.default_rng(3)).sample(2.0, 10.0)
    assert a == b
    t, rh, lux = a
    assert abs(t - EnvField().temperature(2.0, 10.0)) < 1.0 and 0 <= rh <= 1 and lux > 0
