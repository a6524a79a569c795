"""The vehicle clock follows telemetry time stamps, at whatever rate the vehicle runs."""

from companion.core.clock import VehicleClock


def test_follows_a_sped_up_vehicle() -> None:
    c = VehicleClock()
    for k in range(40):  # 10 Hz wall, vehicle running 20x
        c.observe(k * 0.1, int(k * 0.1 * 20 * 1000))
    assert abs(c.rate - 20.0) < 1e-6
    assert abs(c.now(3.95) - (3.9 * 20 + 0.05 * 20)) < 1e-6
    assert abs(c.wall_interval(0.5) - 0.025) < 1e-9


def test_never_goes_backwards_and_detects_reboot() -> None:
    c = VehicleClock()
    c.observe(0.0, 100_000)
    c.observe(1.5, 101_500)
    t1 = c.now(1.6)
    c.observe(1.7, 101_550)  # late stamp: extrapolation would go back
    assert c.now(1.7) >= t1
    assert c.observe(2.0, 2_000) is True  # time_boot_ms jumped back: reboot
    assert c.reboots == 1
    assert abs(c.now(2.0) - 2.0) < 1e-9


def test_unsynced_clock_is_wall_time() -> None:
    c = VehicleClock()
    assert not c.synced and c.now(12.5) == 12.5
