"""Model frame <-> MAVLink (NED/FRD, lat/lon, PWM) conversions: table-driven round trips and fixed facts."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bridge import frames
from bridge.frames import Home, ServoRange

ANGLE = st.floats(-math.pi, math.pi, allow_nan=False)


@pytest.mark.parametrize("alpha, yaw_deg", [
    (0.0, 90.0),            # model +x is east
    (math.pi / 2, 0.0),     # model +y is north
    (-math.pi / 2, 180.0),  # the spec's start heading: due south
    (math.pi, -90.0),       # west
    (math.pi / 4, 45.0),    # north-east
])
def test_yaw_table(alpha, yaw_deg):
    yaw = frames.yaw_from_alpha(alpha)
    assert math.isclose(frames.wrap_360(math.degrees(yaw)), frames.wrap_360(yaw_deg), abs_tol=1e-9)
    assert math.isclose(math.cos(frames.alpha_from_yaw(yaw) - alpha), 1.0, abs_tol=1e-12)


@given(ANGLE, ANGLE)
def test_attitude_round_trip(alpha, beta):
    assert math.isclose(math.cos(frames.alpha_from_yaw(frames.yaw_from_alpha(alpha)) - alpha), 1.0, abs_tol=1e-12)
    assert frames.beta_from_roll(frames.roll_from_beta(beta)) == beta


def test_roll_and_turn_senses():
    # mast to port (beta > 0) is roll to port, negative in FRD
    assert frames.roll_from_beta(0.2) == -0.2
    # heading vector and NED yaw agree: a step along the heading moves north by cos(yaw), east by sin(yaw)
    alpha = 0.7
    n, e = frames.ne_from_xy(math.cos(alpha), math.sin(alpha))
    yaw = frames.yaw_from_alpha(alpha)
    assert math.isclose(n, math.cos(yaw), abs_tol=1e-12) and math.isclose(e, math.sin(yaw), abs_tol=1e-12)


@pytest.mark.parametrize("wind, from_deg", [((-8.0, 0.0), 90.0), ((0.0, -5.0), 0.0), ((5.0, 0.0), 270.0),
                                            ((0.0, 3.0), 180.0), ((-1.0, -1.0), 45.0)])
def test_wind_from_direction(wind, from_deg):
    """WIND.direction is where the wind comes FROM: the mean wind (toward world -x) comes from the east."""
    assert math.isclose(frames.wind_from_deg(*wind), from_deg, abs_tol=1e-9)


def test_apparent_wind_sides():
    # boat at rest heading north (alpha = pi/2), wind blowing toward west: it comes from the east, the starboard beam
    speed, angle = frames.apparent_wind(-8.0, 0.0, 0.0, 0.0, math.pi / 2)
    assert math.isclose(speed, 8.0) and math.isclose(angle, math.pi / 2, abs_tol=1e-12)
    # the same in the hull frame (ccw positive = from port) is -pi/2
    assert math.isclose(frames.wind_from_hull(-8.0, 0.0, 0.0, 0.0, math.pi / 2), -math.pi / 2, abs_tol=1e-12)
    # a boat moving north at 3 m/s in calm air feels 3 m/s from dead ahead
    speed, angle = frames.apparent_wind(0.0, 0.0, 0.0, 3.0, math.pi / 2)
    assert math.isclose(speed, 3.0) and abs(angle) < 1e-12


@pytest.mark.parametrize("north, east", [(0.0, 0.0), (1000.0, 0.0), (0.0, 1000.0), (-707.0, 707.0), (123.4, -56.7)])
def test_latlon_round_trip_table(north, east):
    home = Home()
    lat, lon = home.latlon(north, east)
    n2, e2 = home.ne(lat, lon)
    assert math.isclose(n2, north, abs_tol=1e-6) and math.isclose(e2, east, abs_tol=1e-6)
    # and through the wire's 1e-7 degree integers: within 2 cm
    n3, e3 = home.ne(frames.from_e7(frames.deg_e7(lat)), frames.from_e7(frames.deg_e7(lon)))
    assert abs(n3 - north) < 0.02 and abs(e3 - east) < 0.02


def test_latlon_scale_as_ardupilot():
    home = Home()
    lat, lon = home.latlon(1000.0, 0.0)
    assert math.isclose((lat - home.lat_deg) * 1e7, 1000.0 / frames.LOCATION_SCALING_FACTOR, rel_tol=1e-9)
    lat, lon = home.latlon(0.0, 1000.0)
    expected = 1000.0 / frames.LOCATION_SCALING_FACTOR / math.cos(math.radians(home.lat_deg))
    assert lat == home.lat_deg and math.isclose((lon - home.lon_deg) * 1e7, expected, rel_tol=1e-9)
    assert frames.SITL_HOME == (-35.363261, 149.165230, 584.0)


@given(st.floats(-1000, 1000), st.floats(-1000, 1000), st.floats(-80, 80), st.floats(-179, 179))
def test_latlon_round_trip_anywhere(north, east, lat0, lon0):
    home = Home(lat0, lon0, 0.0)
    n2, e2 = home.ne(*home.latlon(north, east))
    assert abs(n2 - north) < 1e-5 and abs(e2 - east) < 1e-5


def test_home_validates():
    with pytest.raises(ValueError, match="home latitude"):
        Home(95.0, 0.0, 0.0)


@pytest.mark.parametrize("servo", [ServoRange(), ServoRange(1100, 1450, 1900), ServoRange(1000, 1500, 2000, True)])
def test_rudder_pwm_round_trip(servo):
    rmax = math.pi / 4
    for pwm in range(servo.min_us, servo.max_us + 1, 25):
        gamma = frames.rudder_from_pwm(pwm, servo, rmax)
        assert abs(frames.pwm_from_rudder(gamma, servo, rmax) - pwm) <= 1
    assert frames.rudder_from_pwm(servo.trim_us, servo, rmax) == 0.0


def test_rudder_sense_and_ends():
    servo, rmax = ServoRange(), math.pi / 4
    assert frames.rudder_from_pwm(2000, servo, rmax) == pytest.approx(rmax)   # full starboard = +gamma
    assert frames.rudder_from_pwm(1000, servo, rmax) == pytest.approx(-rmax)
    assert frames.rudder_from_pwm(2600, servo, rmax) == pytest.approx(rmax)   # clamped
    assert frames.rudder_from_pwm(2000, ServoRange(reversed=True), rmax) == pytest.approx(-rmax)


@pytest.mark.parametrize("servo", [ServoRange(), ServoRange(1100, 1500, 1900, True)])
def test_sheet_pwm_round_trip(servo):
    smax = math.pi / 2
    for pwm in range(servo.min_us, servo.max_us + 1, 25):
        assert abs(frames.pwm_from_sheet(frames.sheet_from_pwm(pwm, servo, smax), servo, smax) - pwm) <= 1
    assert frames.sheet_from_pwm(1000, ServoRange(), smax) == 0.0          # sheeted in
    assert frames.sheet_from_pwm(2000, ServoRange(), smax) == smax         # fully eased
    assert frames.sheet_from_pwm(1500, ServoRange(), smax) == pytest.approx(math.pi / 4)  # the spec's start sail


def test_sheeted_sail_goes_to_leeward():
    # wind from port (+): the chord's forward end toward port, delta > 0 (boom out to starboard)
    assert frames.sheeted_sail_angle(0.8, 1.2, 0.0) == pytest.approx(0.8)
    assert frames.sheeted_sail_angle(0.8, -1.2, 0.0) == pytest.approx(-0.8)
    # eased beyond the wind angle the sail streams with the wind (luffs): |delta| = |wind angle|
    assert frames.sheeted_sail_angle(1.5, 0.3, 0.0) == pytest.approx(0.3)
    # dead run: the boom stays on its side
    assert frames.sheeted_sail_angle(1.5, -3.1, 0.7) == pytest.approx(1.5)
    assert frames.sheeted_sail_angle(1.5, 3.1, -0.7) == pytest.approx(-1.5)


def test_wire_scaling():
    assert frames.deg_e7(-35.363261) == -353632610
    assert frames.cdeg(359.994) == 35999
    assert frames.cm_s(1.234) == 123 and frames.mm(584.0) == 584000
    assert frames.wrap_360(-0.0) == 0.0 and frames.wrap_360(360.0) == 0.0
