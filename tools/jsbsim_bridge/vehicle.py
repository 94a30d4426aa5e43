"""A JSBSim aircraft with the bridge's own autopilot and sensors, stepped by the caller (no
sockets, no clock: time is JSBSim's own, advanced one model step per `step()`).

The autopilot is a flight-path-angle loop on the elevator (every vertical mode ends in a
flight-path command gamma_c), an autothrottle holding airspeed, and a bank-angle hold on the
ailerons with a sideslip loop on the rudder so turns are coordinated:

    altitude hold -> climb-rate target -> gamma target, slewed at most at a_max / V
    climb-rate hold -> gamma target = asin(V_y,c / V), slewed the same way
    vertical-acceleration tracking -> gamma_c integrates a_c / V
    pitch stick -> a_c = stick * a_max (fly-by-wire), throttle stick -> throttle

Gains are scheduled on dynamic pressure against the trim point of each aircraft.
"""

import contextlib
import math
import os
import random

import jsbsim

G0_M_S2 = 9.80665
FT_M = 0.3048
KT_M_S = 0.514444

# The aircraft flown, from the JSBSim wheel's own aircraft/ directory. Trim point, limits and
# loop gains (elevator, aileron, rudder are JSBSim's normalised -1..1 commands; gains per rad,
# per rad/s, per m/s).
AIRCRAFT = {
    "c172x": {
        "altitude_m": 1500.0, "airspeed_kt": 100.0,
        "accel_max_m_s2": 2.5, "climb_max_m_s": 4.0,
        "k_gamma": 12.0, "ki_gamma": 1.0, "k_q": 4.0,
        "k_phi": 1.2, "k_p": 0.25, "k_beta": 2.0,
        "k_speed": 0.04, "ki_speed": 0.01,
    },
    "737": {
        "altitude_m": 4500.0, "airspeed_kt": 250.0,
        "accel_max_m_s2": 2.5, "climb_max_m_s": 10.0,
        "k_gamma": 12.0, "ki_gamma": 0.5, "k_q": 1.0,
        "k_phi": 1.5, "k_p": 0.4, "k_beta": 2.0,
        "k_speed": 0.03, "ki_speed": 0.006,
    },
}

LATITUDE_DEG = 47.45
LONGITUDE_DEG = 8.56
# A command of these kinds older than this falls back (accel: a_c = 0, sticks: centred), as the
# built-in vehicle does (docs/design.md, "MAVLink").
COMMAND_TIMEOUT_S = 3.0
# Full roll stick (MANUAL_CONTROL y = ±1000, RC channel 1 at 1000/2000 µs) and the bank limit.
STICK_BANK_MAX_DEG = 45.0
STICK_TIMEOUT_S = 1.0
# Integral rate of the bank and sideslip loops, relative to their proportional gains.
LATERAL_KI_PER_S = 0.5


def clamp(x, lo, hi):
    return lo if x < lo else hi if x > hi else x


@contextlib.contextmanager
def quiet_stdout():
    """JSBSim's C++ banner goes to file descriptor 1; the scripts keep stdout for their result."""
    sys_stdout = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(sys_stdout, 1)
        os.close(sys_stdout)
        os.close(devnull)


class Autopilot:
    """Vertical mode, bank and speed targets, and the loops that turn them into surfaces."""

    def __init__(self, cfg, trim):
        self.cfg = cfg
        self.qbar_ref = trim["qbar_psf"]
        self.mode = "altitude"
        self.altitude_target_m = trim["altitude_m"]
        self.climb_target_m_s = 0.0
        self.accel_target_m_s2 = 0.0
        self.gamma_target_rad = 0.0
        self.bank_target_rad = 0.0
        self.airspeed_target_m_s = trim["airspeed_m_s"]
        self.manual_throttle = None
        self.last_command_s = 0.0
        self.last_stick_s = -1e9
        self.gamma_cmd_rad = 0.0
        self.elev_i = trim["elevator"]
        self.aileron_i = 0.0
        self.rudder_i = 0.0
        self.thr_i = trim["throttle"]
        self.applied_accel_m_s2 = 0.0

    # --- targets, from the bridge's command handling -------------------------------------
    # Every setter ignores a non-finite target: a NaN from the link must not reach JSBSim.
    def hold_altitude(self, altitude_m, now_s):
        if not math.isfinite(altitude_m):
            return
        self.mode, self.altitude_target_m, self.last_command_s = "altitude", altitude_m, now_s

    def hold_climb(self, climb_m_s, now_s):
        if not math.isfinite(climb_m_s):
            return
        self.mode, self.climb_target_m_s, self.last_command_s = "climb", climb_m_s, now_s

    def track_accel(self, accel_m_s2, now_s):
        if not math.isfinite(accel_m_s2):
            return
        self.mode, self.accel_target_m_s2, self.last_command_s = "accel", accel_m_s2, now_s

    def hold_gamma(self, gamma_rad, now_s):
        if not math.isfinite(gamma_rad):
            return
        self.mode, self.gamma_target_rad, self.last_command_s = "gamma", gamma_rad, now_s

    def sticks(self, pitch, roll, throttle, now_s):
        """pitch, roll in -1..1 (pitch positive pushes: nose down), throttle 0..1 or None."""
        if not (math.isfinite(pitch) and math.isfinite(roll)):
            return
        self.mode = "stick"
        self.accel_target_m_s2 = -clamp(pitch, -1.0, 1.0) * self.cfg["accel_max_m_s2"]
        self.bank_target_rad = math.radians(clamp(roll, -1.0, 1.0) * STICK_BANK_MAX_DEG)
        if throttle is not None:
            self.manual_throttle = clamp(throttle, 0.0, 1.0)
        self.last_stick_s = self.last_command_s = now_s

    def set_bank(self, bank_rad):
        if not math.isfinite(bank_rad):
            return
        limit = math.radians(STICK_BANK_MAX_DEG)
        self.bank_target_rad = clamp(bank_rad, -limit, limit)

    def vertical_target_fresh(self, now_s):
        """A position, velocity, acceleration or stick command is in force (not a pitch one)."""
        return self.mode != "gamma" and now_s - self.last_command_s < COMMAND_TIMEOUT_S

    # --- the loops ------------------------------------------------------------------------
    def update(self, s, dt_s):
        """Surfaces (elevator, aileron, rudder, throttle) for state `s` (see Vehicle.state)."""
        cfg, now = self.cfg, s["time_s"]
        v = max(s["speed_m_s"], 10.0)  # inertial speed: gamma = asin(V_y / v)
        gamma = math.asin(clamp(s["climb_m_s"] / max(s["speed_m_s"], 1.0), -1.0, 1.0))
        a_max = cfg["accel_max_m_s2"]
        if self.mode == "stick" and now - self.last_stick_s > STICK_TIMEOUT_S:
            self.accel_target_m_s2, self.bank_target_rad = 0.0, 0.0
        if self.mode == "accel" and now - self.last_command_s > COMMAND_TIMEOUT_S:
            self.accel_target_m_s2 = 0.0

        if self.mode in ("accel", "stick"):
            a_c = clamp(self.accel_target_m_s2, -a_max, a_max)
            self.gamma_cmd_rad += a_c / v * dt_s
            # gamma_c may lead the aircraft, not run away from it.
            self.gamma_cmd_rad = clamp(self.gamma_cmd_rad, gamma - 0.1, gamma + 0.1)
        else:
            if self.mode == "altitude":
                climb = clamp(0.25 * (self.altitude_target_m - s["altitude_m"]),
                              -cfg["climb_max_m_s"], cfg["climb_max_m_s"])
                target = math.asin(clamp(climb / v, -0.5, 0.5))
            elif self.mode == "climb":
                climb = clamp(self.climb_target_m_s, -cfg["climb_max_m_s"], cfg["climb_max_m_s"])
                target = math.asin(clamp(climb / v, -0.5, 0.5))
            else:
                target = self.gamma_target_rad
            slew = a_max / v * dt_s
            a_c = clamp(target - self.gamma_cmd_rad, -slew, slew) / dt_s * v
            self.gamma_cmd_rad += a_c / v * dt_s
        self.gamma_cmd_rad = clamp(self.gamma_cmd_rad, -0.3, 0.3)
        self.applied_accel_m_s2 = a_c

        scale = clamp(self.qbar_ref / max(s["qbar_psf"], 1.0), 0.2, 5.0)
        e_gamma = self.gamma_cmd_rad - gamma
        # Positive elevator is nose down in JSBSim; the integrator also carries the extra lift
        # a banked turn needs.
        self.elev_i = clamp(self.elev_i - cfg["ki_gamma"] * scale * e_gamma * dt_s, -1.0, 1.0)
        elevator = clamp(self.elev_i - scale * (cfg["k_gamma"] * e_gamma - cfg["k_q"] * s["q_rad_s"]),
                         -1.0, 1.0)

        # Integrators: a steady turn needs steady aileron and rudder against the roll and yaw
        # moments of the turn (without them the 737 settles 2.5° short of a 30° bank).
        e_phi = self.bank_target_rad - s["phi_rad"]
        if abs(e_phi) < math.radians(5.0):  # not while rolling into a turn: no overshoot
            self.aileron_i = clamp(self.aileron_i + LATERAL_KI_PER_S * cfg["k_phi"] * scale
                                   * e_phi * dt_s, -0.5, 0.5)
        aileron = clamp(self.aileron_i + scale * (cfg["k_phi"] * e_phi - cfg["k_p"] * s["p_rad_s"]),
                        -1.0, 1.0)
        # Positive rudder command yaws the nose left here (it raises beta): rudder = -k beta.
        self.rudder_i = clamp(self.rudder_i - LATERAL_KI_PER_S * cfg["k_beta"] * scale
                              * s["beta_rad"] * dt_s, -0.5, 0.5)
        rudder = clamp(self.rudder_i - scale * cfg["k_beta"] * s["beta_rad"], -1.0, 1.0)

        if self.manual_throttle is not None:
            throttle = self.manual_throttle
        else:
            e_v = self.airspeed_target_m_s - s["airspeed_m_s"]
            self.thr_i = clamp(self.thr_i + cfg["ki_speed"] * e_v * dt_s, 0.0, 1.0)
            throttle = clamp(self.thr_i + cfg["k_speed"] * e_v, 0.0, 1.0)
        return elevator, aileron, rudder, throttle


class Vehicle:
    """One JSBSim aircraft, trimmed level at its AIRCRAFT point, flown by an Autopilot."""

    def __init__(self, aircraft):
        if aircraft not in AIRCRAFT:
            raise ValueError(f"unknown aircraft {aircraft!r} (known: {', '.join(AIRCRAFT)})")
        cfg = AIRCRAFT[aircraft]
        with quiet_stdout():
            fdm = jsbsim.FGFDMExec(None)
            fdm.set_debug_level(0)
            loaded = fdm.load_model(aircraft)
        if not loaded:
            raise ValueError(f"JSBSim could not load {aircraft!r}")
        # Some aircraft files ask for a CSV log in the working directory (c172x: JSBout172B.csv).
        output = 0
        while fdm.get_output_filename(output):
            fdm.set_output_filename(output, os.devnull)
            output += 1
        fdm["ic/h-sl-ft"] = cfg["altitude_m"] / FT_M
        fdm["ic/vc-kts"] = cfg["airspeed_kt"]
        fdm["ic/psi-true-deg"] = 90.0
        fdm["ic/lat-geod-deg"] = LATITUDE_DEG
        fdm["ic/long-gc-deg"] = LONGITUDE_DEG
        fdm["ic/gamma-deg"] = 0.0
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        fdm["simulation/do_simple_trim"] = 1  # raises TrimFailureError if it cannot
        self.fdm = fdm
        self.dt_s = fdm.get_delta_t()
        self.engines = max(1, int(fdm.get_propulsion().get_num_engines()))
        self.time_s = 0.0
        self.home_altitude_m = fdm["position/h-sl-meters"]
        self.home = (fdm["position/lat-geod-deg"], fdm["position/long-gc-deg"])
        self.prev_climb_m_s = self._climb()
        self.accel_m_s2 = 0.0
        s = self.state()
        self.autopilot = Autopilot(cfg, {
            "qbar_psf": fdm["aero/qbar-psf"], "altitude_m": s["altitude_m"],
            "airspeed_m_s": s["airspeed_m_s"], "elevator": fdm["fcs/elevator-cmd-norm"],
            "throttle": fdm["fcs/throttle-cmd-norm"],
        })

    def _climb(self):
        return -self.fdm["velocities/v-down-fps"] * FT_M

    def state(self):
        f = self.fdm
        vn, ve, vd = (f["velocities/v-north-fps"] * FT_M, f["velocities/v-east-fps"] * FT_M,
                      f["velocities/v-down-fps"] * FT_M)
        return {
            "time_s": self.time_s,
            "altitude_m": f["position/h-sl-meters"],
            "climb_m_s": -vd,
            "accel_m_s2": self.accel_m_s2,
            "v_ned_m_s": (vn, ve, vd),
            "speed_m_s": math.sqrt(vn * vn + ve * ve + vd * vd),
            "airspeed_m_s": f["velocities/vc-kts"] * KT_M_S,
            "groundspeed_m_s": math.hypot(vn, ve),
            "lat_deg": f["position/lat-geod-deg"], "lon_deg": f["position/long-gc-deg"],
            "phi_rad": f["attitude/phi-rad"], "theta_rad": f["attitude/theta-rad"],
            "psi_rad": f["attitude/psi-rad"],
            "p_rad_s": f["velocities/p-rad_sec"], "q_rad_s": f["velocities/q-rad_sec"],
            "r_rad_s": f["velocities/r-rad_sec"],
            "alpha_rad": f["aero/alpha-rad"], "beta_rad": f["aero/beta-rad"],
            "qbar_psf": f["aero/qbar-psf"],
            # Specific force at the centre of gravity, body axes (FRD), m/s²: where an
            # autopilot's IMU sits (or what its estimator refers it to). Not the pilot's eye
            # point: 14 m ahead of the 737's CG it adds l·q̇, a 90 ms lead on the
            # vertical acceleration in a pitch manoeuvre. N_z is the load factor (up, g).
            "specific_force_m_s2": (f["accelerations/Nx"] * G0_M_S2,
                                    f["accelerations/Ny"] * G0_M_S2,
                                    -f["accelerations/Nz"] * G0_M_S2),
            "elevator_rad": f["fcs/elevator-pos-rad"],
            "throttle": f["fcs/throttle-cmd-norm"],
        }

    def step(self):
        """One JSBSim step under the autopilot; returns the new state."""
        f = self.fdm
        elevator, aileron, rudder, throttle = self.autopilot.update(self.state(), self.dt_s)
        f["fcs/elevator-cmd-norm"] = elevator
        f["fcs/aileron-cmd-norm"] = aileron
        f["fcs/rudder-cmd-norm"] = rudder
        for i in range(self.engines):
            f[f"fcs/throttle-cmd-norm[{i}]"] = throttle
        f.run()
        self.time_s += self.dt_s
        climb = self._climb()
        # The mean vertical acceleration over the step: JSBSim's state is smooth at its rate.
        self.accel_m_s2 = (climb - self.prev_climb_m_s) / self.dt_s
        self.prev_climb_m_s = climb
        return self.state()


class Sensors:
    """What the vehicle's instruments report: exact, or with noise and a slow baro drift. Noisy
    values are quantised like the MAVLink fields that carry them (mm, cm/s, mG)."""

    BARO_SIGMA_M = 0.3
    # Gauss-Markov drift: 1.0 m standard deviation, 60 s correlation time.
    BARO_DRIFT_SIGMA_M = 1.0
    BARO_DRIFT_TAU_S = 60.0
    CLIMB_SIGMA_M_S = 0.1
    IMU_SIGMA_M_S2 = 0.3

    def __init__(self, noisy, seed):
        self.noisy = noisy
        self.rng = random.Random(seed)
        self.drift_m = 0.0
        self.last_s = None

    def read(self, s):
        """(altitude m, climb m/s, specific force body m/s² (x, y, z)) for state `s`."""
        h, climb, f = s["altitude_m"], s["climb_m_s"], s["specific_force_m_s2"]
        if not self.noisy:
            return h, climb, f
        if self.last_s is not None:
            dt = max(0.0, s["time_s"] - self.last_s)
            k = math.exp(-dt / self.BARO_DRIFT_TAU_S)
            self.drift_m = k * self.drift_m + self.BARO_DRIFT_SIGMA_M * math.sqrt(1 - k * k) \
                * self.rng.gauss(0.0, 1.0)
        self.last_s = s["time_s"]
        g = self.rng.gauss
        h = round((h + self.drift_m + g(0.0, self.BARO_SIGMA_M)) * 1000.0) / 1000.0
        climb = round((climb + g(0.0, self.CLIMB_SIGMA_M_S)) * 100.0) / 100.0
        mg = G0_M_S2 / 1000.0
        f = tuple(round((a + g(0.0, self.IMU_SIGMA_M_S2)) / mg) * mg for a in f)
        return h, climb, f
