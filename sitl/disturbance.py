"""Wind and GPS error for a SITL flight: seeded, written down, replayable.

Standard library only (like the rest of ``sitl/``). A :class:`Disturbance` is everything one flight
is disturbed by, drawn from one seed: wind (SITL's own SIM_WIND_* model) and a time-correlated GPS
position error driven into the simulated GPS during the flight. ``to_dict()`` goes into run.json;
``Disturbance.from_dict`` (or the same command-line options and seed) flies it again exactly.

What the firmware offers (read in ArduPilot's libraries/SITL): SIM_GPS1_GLTCH_X/Y/Z are added to
every simulated GPS fix (SIM_GPS.cpp, after the lag interpolation): X to the latitude and Y to the
longitude *in degrees*, Z to the altitude in metres; the velocity the GPS reports stays the true
one (a real receiver's Doppler velocity is far better than its position too). SIM_GPS1_NOISE is
not a random error: it is a sine of period 12.6 s on the altitude (``noise * sin(now_ms * 0.0005)``),
so it is not used. SIM_WIND_DIR is where the wind comes *from* (SIM_Aircraft.cpp negates the vector),
SIM_WIND_TURB adds filtered random gusts, SIM_WIND_T 1 makes the wind the same at every height
(the default, a square-law profile up to 60 m, would give a 5 m/s wind as about 1.4 m/s at 5 m).

The GPS error is, per axis, a first-order Gauss-Markov (Ornstein-Uhlenbeck) process sampled exactly
on a grid of ``dt`` vehicle seconds, x[k+1] = phi x[k] + s sqrt(1 - phi^2) w[k], phi = exp(-dt/tau),
smoothed by a 5 s first-order lag (see :class:`GaussMarkov` for why) and scaled to the stated sigma.
Its statistics are tested on a long seeded series (tests/test_disturbance.py). Sizes (docs/sitl.md
has the sources):

- ``standard``: a u-blox M8 without corrections, 2.5 m CEP horizontal (NEO-M8N data sheet,
  UBX-15031086, GPS only). For a circular normal error CEP = 1.1774 sigma per axis, so sigma =
  2.12 m east and north. Vertical: u-blox publishes none; 1.7 times the horizontal sigma (VDOP is
  typically 1.5-2 times HDOP), 3.6 m. tau = 60 s: the autocorrelation of a standalone receiver's
  horizontal error bends at about one minute (D. L. Wilson, "GPS correlation of errors",
  erols.com/dlwilson/gpscorr.htm; single-frequency errors fit an Ornstein-Uhlenbeck process, Sensors
  2020, 20(21), 6050).
- ``rtk``: a u-blox NEO-M8P rover in RTK fixed mode, 0.025 m + 1 ppm CEP (NEO-M8P data sheet,
  UBX-15016656), 1 ppm of a 1 km baseline added: 0.026 m CEP, sigma 0.022 m per axis, vertical
  0.037 m (same 1.7). tau = 10 s: no published figure; RTK fixed errors are short-correlated
  multipath, and at this size tau hardly matters.
"""
from __future__ import annotations

import math
import random
from dataclasses import asdict, dataclass, field

WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3
CEP_PER_SIGMA = math.sqrt(2.0 * math.log(2.0))  # CEP of a circular normal error, in per-axis sigmas
VERTICAL_PER_HORIZONTAL = 1.7


@dataclass(frozen=True)
class GpsErrorModel:
    name: str
    sigma_h_m: float  # per horizontal axis (east, north)
    sigma_v_m: float
    tau_s: float
    source: str

    @classmethod
    def from_cep(cls, name: str, cep_m: float, tau_s: float, source: str) -> "GpsErrorModel":
        sigma = cep_m / CEP_PER_SIGMA
        return cls(name, sigma, VERTICAL_PER_HORIZONTAL * sigma, tau_s, source)


GPS_MODELS: dict[str, GpsErrorModel | None] = {
    "none": None,
    "rtk": GpsErrorModel.from_cep("rtk", 0.026, 10.0, "u-blox NEO-M8P data sheet UBX-15016656: 0.025 m + 1 ppm CEP (RTK fixed)"),
    "standard": GpsErrorModel.from_cep("standard", 2.5, 60.0, "u-blox NEO-M8N data sheet UBX-15031086: 2.5 m CEP (GPS)"),
}
GPS_DT_S = 0.2  # the simulated GPS's own rate (SIM_GPS1_HZ 5): one error sample per fix
GPS_SMOOTH_S = 5.0  # the lag that makes the error drift smoothly (see GaussMarkov)
# Gusts, where they replace SITL's own turbulence (its filtered white noise comes from the simulator's
# random generator, whose sequence depends on how long the simulation ran before take-off): a Dryden-like
# time scale of seconds for a small multicopter near the ground.
GUST_TAU_S = 2.0
# ... through a first-order lag, so that the wind changes little from one 0.2 s sample to the next: the script
# that sets it runs in the simulator's own thread, a few milliseconds late now and then, and a step of the
# wind is felt the moment it is set (unsmoothed, 0.9 m/s a step at 2 m/s: replays then differed by 0.05 m).
GUST_SMOOTH_S = 1.0


def derive_seed(seed: int, *names) -> int:
    """A seed for one part of one run, from the campaign seed and names (stable across Python runs)."""
    return random.Random(":".join(str(p) for p in (seed, *names))).getrandbits(63)


class GaussMarkov:
    """Three independent Gauss-Markov errors (east, north, up) on a vehicle-time grid, smoothed.

    Per axis: u, a first-order Gauss-Markov process (time constant ``tau``), through a first-order lag
    (``smooth_s``): y[k] = psi y[k-1] + (1 - psi) u[k], psi = exp(-dt / smooth_s), scaled so that y's
    standard deviation is the model's sigma. Why the lag: a plain first-order process steps by
    sigma sqrt(1 - phi^2), 0.17 m between 5 Hz fixes for the standard model, a random walk of about
    0.9 m/s that no receiver shows (its error drifts slowly and its Doppler velocity agrees with its
    position), and in SITL it kept ArduCopter's land detector from seeing a landing for 150 s. With the
    lag the error drifts at about 0.1 m/s. Started from the stationary law (a burn-in of 10 time
    constants), so t = 0 is a receiver that has been on for a while.

    ``at(t)`` is the sample of the grid cell t falls in, a function of the seed and t only: whenever
    the driver asks, it gets the same series, whatever the wall clock or the speed-up did.
    """

    def __init__(self, model: GpsErrorModel, seed: int, dt: float = GPS_DT_S, smooth_s: float = GPS_SMOOTH_S):
        self.model, self.seed, self.dt, self.smooth_s = model, seed, dt, smooth_s
        self.phi = math.exp(-dt / model.tau_s)
        self.psi = math.exp(-dt / smooth_s) if smooth_s > 0 else 0.0
        phi, psi = self.phi, self.psi
        b = 1.0 - psi
        # Var(y) / Var(u) for y[k] = psi y[k-1] + b u[k], u an AR(1) with coefficient phi.
        ratio = b * b * (1 + phi * psi) / ((1 - psi * psi) * (1 - phi * psi)) if psi > 0 else 1.0
        self._gain = math.sqrt(1.0 - phi ** 2)
        self._rng = random.Random(seed)
        self._sig_u = tuple(s / math.sqrt(ratio) for s in (model.sigma_h_m, model.sigma_h_m, model.sigma_v_m))
        u = [s * self._rng.gauss(0.0, 1.0) for s in self._sig_u]
        y = list(u)
        for _ in range(int(10 * max(model.tau_s, smooth_s) / dt)):  # burn-in to the stationary law
            u, y = self._step(u, y)
        self._state = (u, y)
        self._series: list[tuple[float, float, float]] = [tuple(y)]

    def _step(self, u, y):
        u = [self.phi * ui + s * self._gain * self._rng.gauss(0.0, 1.0) for ui, s in zip(u, self._sig_u)]
        y = [self.psi * yi + (1.0 - self.psi) * ui for yi, ui in zip(y, u)]
        return u, y

    def _extend(self, k: int) -> None:
        while len(self._series) <= k:
            self._state = self._step(*self._state)
            self._series.append(tuple(self._state[1]))

    def autocorrelation(self, lag: int) -> float:
        """The process's autocorrelation at ``lag`` grid steps (two real poles, phi and psi)."""
        phi, psi = self.phi, self.psi
        if psi == 0:
            return phi ** lag
        return (phi ** (lag + 1) * (1 - psi * psi) - psi ** (lag + 1) * (1 - phi * phi)) / ((phi - psi) * (1 + phi * psi))

    def at(self, t: float) -> tuple[float, float, float]:
        """(east, north, up) error in metres at vehicle time t >= 0 (seconds since boot)."""
        k = max(0, int(math.floor(t / self.dt)))
        self._extend(k)
        return self._series[k]

    def series(self, n: int) -> list[tuple[float, float, float]]:
        self._extend(n - 1)
        return self._series[:n]


def metres_per_degree(lat_deg: float) -> tuple[float, float]:
    """(north, east) metres per degree of latitude / longitude on the WGS84 ellipsoid."""
    s = math.sin(math.radians(lat_deg))
    w = 1.0 - WGS84_E2 * s * s
    m = WGS84_A * (1.0 - WGS84_E2) / w ** 1.5  # meridional radius of curvature
    n = WGS84_A / math.sqrt(w)  # prime vertical
    return math.radians(1.0) * m, math.radians(1.0) * n * math.cos(math.radians(lat_deg))


def glitch_params(error_enu, lat_deg: float) -> dict[str, float]:
    """SIM_GPS1_GLTCH_* for an (east, north, up) error in metres at latitude ``lat_deg``."""
    e, n, u = error_enu
    per_n, per_e = metres_per_degree(lat_deg)
    return {"SIM_GPS1_GLTCH_X": n / per_n, "SIM_GPS1_GLTCH_Y": e / per_e, "SIM_GPS1_GLTCH_Z": u}


@dataclass
class Disturbance:
    """Everything that disturbs one SITL flight; see the module docstring."""

    seed: int = 0
    wind_speed: float = 0.0  # m/s
    wind_dir: float | None = None  # degrees, where the wind comes from; None: drawn from the seed
    turbulence: float = 0.0  # m/s (SIM_WIND_TURB)
    gps: str = "none"
    wind_dir_source: str = field(default="given")

    def __post_init__(self):
        for name in ("wind_speed", "turbulence"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 30):
                raise ValueError(f"--{name.replace('_', '-').replace('-speed', '')}: {v!r} must be between 0 and 30 m/s")
        if self.gps not in GPS_MODELS:
            raise ValueError(f"--gps: {self.gps!r} is not one of {', '.join(GPS_MODELS)}")
        if self.wind_dir is None:
            self.wind_dir = round(random.Random(derive_seed(self.seed, "wind-dir")).uniform(0.0, 360.0), 1)
            self.wind_dir_source = "drawn from the seed"
        elif not (math.isfinite(self.wind_dir) and 0 <= self.wind_dir <= 360):
            raise ValueError(f"--wind-dir: {self.wind_dir!r} must be between 0 and 360 degrees")

    @property
    def gps_model(self) -> GpsErrorModel | None:
        return GPS_MODELS[self.gps]

    @property
    def gps_seed(self) -> int:
        return derive_seed(self.seed, "gps")

    @property
    def active(self) -> bool:
        return self.wind_speed > 0 or self.turbulence > 0 or self.gps_model is not None

    def gust_process(self) -> GaussMarkov | None:
        """The horizontal gusts (east, north) where SITL's own turbulence is replaced (sitl/disturbance_script.py):
        a first-order Gauss-Markov per axis with sigma ``turbulence`` and a time constant of GUST_TAU_S, through
        a GUST_SMOOTH_S lag (scaled back to sigma)."""
        if self.turbulence <= 0:
            return None
        model = GpsErrorModel("gusts", self.turbulence, 0.0, GUST_TAU_S, "plan-and-fly's gusts (sitl/disturbance.py)")
        return GaussMarkov(model, derive_seed(self.seed, "gusts"), smooth_s=GUST_SMOOTH_S)

    def wind_components(self, gust_east: float, gust_north: float) -> tuple[float, float]:
        """(east, north) m/s where the air goes: the mean wind plus a gust."""
        frm = math.radians(self.wind_dir)
        return -self.wind_speed * math.sin(frm) + gust_east, -self.wind_speed * math.cos(frm) + gust_north

    def gps_process(self) -> GaussMarkov | None:
        model = self.gps_model
        return None if model is None else GaussMarkov(model, self.gps_seed)

    def boot_params(self, lat_deg: float) -> dict[str, float]:
        """The SIM_* parameters the simulator boots with: the wind, and the GPS error at t = 0 (so the
        first fix already carries it; the EKF never sees it jump in)."""
        p = {"SIM_WIND_SPD": float(self.wind_speed), "SIM_WIND_DIR": float(self.wind_dir),
             "SIM_WIND_TURB": float(self.turbulence), "SIM_WIND_T": 1.0}
        process = self.gps_process()
        if process is not None:
            p.update(glitch_params(process.at(0.0), lat_deg))
        return p

    def parm_text(self, lat_deg: float, params: dict[str, float] | None = None) -> str:
        """A SITL --defaults file with :meth:`boot_params` (lines under 100 characters); ``params``: those
        already computed (each computation runs the GPS error process's burn-in)."""
        lines = ["# plan-and-fly: this run's disturbance (sitl/disturbance.py), loaded after the vehicle's .parm",
                 f"# seed {self.seed}, wind {self.wind_speed:g} m/s from {self.wind_dir:g} deg, turbulence "
                 f"{self.turbulence:g} m/s, gps {self.gps}"]
        lines += [f"{k:<18} {v:.10g}" for k, v in (params if params is not None else self.boot_params(lat_deg)).items()]
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict:
        d = asdict(self)
        model = self.gps_model
        d["gps_model"] = None if model is None else {**asdict(model), "dt_s": GPS_DT_S, "seed": self.gps_seed,
                                                      "smooth_s": GPS_SMOOTH_S,
                                                      "process": "first-order Gauss-Markov per axis (east, north, up) "
                                                                 "through a first-order lag, scaled to sigma"}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Disturbance":
        return cls(seed=int(d["seed"]), wind_speed=float(d["wind_speed"]), wind_dir=float(d["wind_dir"]),
                   turbulence=float(d["turbulence"]), gps=str(d["gps"]))
