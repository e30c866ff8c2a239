"""Published vehicles as :class:`~bicycle_env.vehicle.params.VehicleParams` presets.

    python -m bicycle_env.vehicle     # prints the table quoted in docs/vehicles.md

Every preset is one entry of :data:`CATALOGUE`: a validated ``VehicleParams`` and the
one-line source of its numbers, side by side, so that a new vehicle is one entry.
:data:`PRESETS` (name -> ``VehicleParams``) and :data:`PRESET_SOURCES` (name -> source)
are read from it, :func:`preset` looks one up. Values the source does not give are
assumptions, named below.

``"report"``: the seed report's vehicle ("Modelling Planar Vehicle Dynamics using
Bicycle model", Vehicle Dynamics I, 2017): ``VehicleParams()``. The report gives m,
Izz, a, b, both cornering stiffnesses, the wheel radii and B = 2; mu = 1.0 and the
steering ratio 16 are this package's assumptions (see ``VehicleParams``).

``"ford_escort"``, ``"bmw_320i"``, ``"vw_vanagon"``: CommonRoad's vehicles 1, 2 and 3
(M. Althoff, "CommonRoad: Vehicle Models", version 2019b, TU Munich; the parameter
files ``parameters_vehicle1/2/3`` of the commonroad-vehicle-models repository, which
give them in US units from Allen et al. 1992, Appendix A). Taken from the source:

* m (MASS, lbf s^2/ft), Izz (IZZ, lbf ft s^2), a and b (LENA, LENB, ft, to the CG),
  converted with 1 lbf = 4.4482216152605 N and 1 ft = 0.3048 m as the source does;
* the effective wheel radius R_w = 0.344 m, for both axles;
* the CG height ``cg_height`` = H_S (ft), the sprung mass's CG height, which
  CommonRoad's single-track model takes for its load transfer (``p.h_s`` of
  ``vehicle_dynamics_st``): 1.95, 2.01355 and 2.63941 ft, i.e. 0.594, 0.614 and
  0.804 m. So these presets move load between the axles when they brake or drive;
  ``replace(cg_height=0.0)`` gives the static loads of the report's model;
* mu = p_Dy1 = 1.0489, the lateral friction of the source's PAC2002 tire;
* the cornering stiffness. CommonRoad's single-track model gives it per unit load,
  C_S = p_Ky1 / p_Dy1 = 20.898 1/rad for both axles, with C_i = mu C_S Fz_i (its
  single-track section and "Conversion of Parameters"). Here C_alpha_i = mu C_S Fz_i = p_Ky1 Fz_i = 21.92 Fz_i [N/rad], with
  Fz_i the static axle loads Fzf = b m g / L, Fzr = a m g / L (g = 9.81 m/s^2, as the
  source). Equal stiffness per unit load on both axles makes these vehicles exactly
  neutral steer: K_us = Fzf/Caf - Fzr/Car = 1/21.92 - 1/21.92 = 0 (the table says
  "neutral").
* shape_factor = p_Cy1 = 1.3507: the seed's nonlinear tire A sin(B atan(C alpha /
  (A B))) is the Magic Formula with curvature E = 0, and its B is the Magic Formula's
  shape factor C_y (the source's p_Ey1 = -0.0075, its shifts and camber terms are left
  out).
* the Magic Formula (``tire="magic_formula"``) of the same PAC2002 tire, both axles:
  C = p_Cy1 = 1.3507, E = p_Ey1 = -0.0074722, D = mu Fz with mu = p_Dy1, and
  B = p_Ky1 / (p_Cy1 p_Dy1) = 15.472 1/rad, the stiffness K_y = p_Ky1 Fz that CommonRoad's
  single-track model takes (MF 5.2's load dependence of K_y, p_Ky2, and the shifts
  p_Hy1, p_Vy1 left out).

The steering ratio is not in the source: 16 is assumed for all three. The source gives
no aerodynamic drag or rolling resistance, so ``drag_area`` and ``rolling_resistance``
stay 0.

``"bus_front_unit"``: the front unit of an articulated city bus (DeFelice,
Mercantini, Schramm and Sorrentino, "Stabilization of articulated buses through
hydraulic joint control: a feasibility study", IAVSD 2023, as given in the bendy-bus
example of B. Minaker's EoM.jl): m = 15,873 kg, Izz = 136,000 kg m^2, a = 2.22 m,
b = 3.68 m, front axle 166,000 N/rad, rear (middle) axle 120,000 N/rad. Taken alone
as a rigid two-axle vehicle: the hitch and the trailer unit are left out, so its
static loads are this unit's own. Assumed: wheel radius 0.5 m (a 22.5 inch bus
tire), mu = 1.0, B = 2 (the seed's), steering ratio 20. The source gives no CG
height or drag: they stay 0, as for the report's vehicle.
"""

from __future__ import annotations

import argparse
import math
import types
from dataclasses import dataclass

from ..common.cli import HelpFormatter
from .params import GRAVITY, NEUTRAL_STEER_TOLERANCE, VehicleParams  # noqa: F401  (the table's tolerance)

# US customary units of the CommonRoad parameter files, as that source converts them.
_POUND_FORCE_N = 4.4482216152605
_FOOT_M = 0.3048
_SLUG_KG = _POUND_FORCE_N / _FOOT_M            # lbf s^2 / ft -> kg
_SLUG_FT2_KG_M2 = _POUND_FORCE_N * _FOOT_M     # lbf ft s^2 -> kg m^2

# The PAC2002 tire of all CommonRoad vehicles (the source's tire parameter table).
_COMMONROAD_P_KY1 = 21.92     # |p_Ky1|: cornering stiffness per unit load [1/rad]
_COMMONROAD_P_DY1 = 1.0489    # lateral friction mu_y [-]
_COMMONROAD_P_CY1 = 1.3507    # Magic Formula shape factor C_y [-]
_COMMONROAD_P_EY1 = -0.0074722  # Magic Formula curvature factor E_y [-]
#: The Magic Formula's B of the source's tire [1/rad]: K_y / (C D) with K_y = p_Ky1 Fz.
_COMMONROAD_MF_B = _COMMONROAD_P_KY1 / (_COMMONROAD_P_CY1 * _COMMONROAD_P_DY1)
_COMMONROAD_WHEEL_RADIUS = 0.344  # m
#: Assumed steering ratios where the source gives none [-].
ASSUMED_CAR_STEERING_RATIO = 16.0
ASSUMED_BUS_STEERING_RATIO = 20.0

def load_proportional_stiffness(mass: float, a: float, b: float, stiffness_per_load: float
                                ) -> tuple[float, float]:
    """Axle cornering stiffnesses (C_alpha_f, C_alpha_r) [N/rad] of a tire whose stiffness
    is ``stiffness_per_load`` [1/rad] times its static axle load: C_i = k Fz_i, with
    Fzf = b m g / L and Fzr = a m g / L (``VehicleParams.static_load_front/rear``)."""
    wheelbase = a + b
    return (stiffness_per_load * b * mass * GRAVITY / wheelbase,
            stiffness_per_load * a * mass * GRAVITY / wheelbase)


@dataclass(frozen=True)
class Preset:
    """A published vehicle: its parameters and the one-line source of its numbers
    (the module docstring has the details)."""

    params: VehicleParams
    source: str


def _commonroad(mass_slug: float, yaw_inertia_slug_ft2: float, a_ft: float, b_ft: float, cg_height_ft: float,
                source: str) -> Preset:
    """A CommonRoad car from its parameter file's MASS, IZZ, LENA, LENB and H_S (US units)."""
    mass = mass_slug * _SLUG_KG
    a = a_ft * _FOOT_M
    b = b_ft * _FOOT_M
    front, rear = load_proportional_stiffness(mass, a, b, _COMMONROAD_P_KY1)
    return Preset(VehicleParams(
        mass=mass, yaw_inertia=yaw_inertia_slug_ft2 * _SLUG_FT2_KG_M2, a=a, b=b,
        cornering_stiffness_front=front, cornering_stiffness_rear=rear,
        wheel_radius_front=_COMMONROAD_WHEEL_RADIUS, wheel_radius_rear=_COMMONROAD_WHEEL_RADIUS,
        mu=_COMMONROAD_P_DY1, shape_factor=_COMMONROAD_P_CY1,
        steering_ratio=ASSUMED_CAR_STEERING_RATIO, cg_height=cg_height_ft * _FOOT_M,
        mf_b_front=_COMMONROAD_MF_B, mf_c_front=_COMMONROAD_P_CY1, mf_e_front=_COMMONROAD_P_EY1,
        mf_b_rear=_COMMONROAD_MF_B, mf_c_rear=_COMMONROAD_P_CY1, mf_e_rear=_COMMONROAD_P_EY1), source)


#: Name -> preset vehicle and its source (read-only); a new vehicle is one entry.
CATALOGUE: types.MappingProxyType = types.MappingProxyType({
    "report": Preset(VehicleParams(),
                     "seed report (Vehicle Dynamics I, 2017); mu 1.0 and steering ratio 16 assumed"),
    # CommonRoad vehicles 1-3: MASS, IZZ, LENA, LENB, H_S of parameters_vehicle1/2/3.
    "ford_escort": _commonroad(84.0, 1135.0, 2.9, 4.95, 1.95,
                               "CommonRoad vehicle 1 (Althoff, CommonRoad: Vehicle Models 2019b), its CG height "
                               "h_s and its PAC2002 tire's Magic Formula B, C, E; steering ratio assumed"),
    "bmw_320i": _commonroad(74.91452, 1321.416, 3.793293, 4.667707, 2.01355,
                            "CommonRoad vehicle 2, its h_s and its tire's Magic Formula; steering ratio assumed"),
    "vw_vanagon": _commonroad(101.3367, 1824.078, 3.775563, 4.334437, 2.639405,
                              "CommonRoad vehicle 3, its h_s and its tire's Magic Formula; steering ratio assumed"),
    "bus_front_unit": Preset(
        VehicleParams(mass=15873.0, yaw_inertia=136000.0, a=2.22, b=3.68,
                      cornering_stiffness_front=166000.0, cornering_stiffness_rear=120000.0,
                      wheel_radius_front=0.5, wheel_radius_rear=0.5, mu=1.0, shape_factor=2.0,
                      steering_ratio=ASSUMED_BUS_STEERING_RATIO),
        "front unit of the articulated bus of DeFelice et al., IAVSD 2023, alone; "
        "wheel radius, mu, B and steering ratio assumed"),
})

#: Name -> preset vehicle (read-only), from :data:`CATALOGUE`.
PRESETS: types.MappingProxyType = types.MappingProxyType({name: e.params for name, e in CATALOGUE.items()})

#: Name -> one-line source of the preset, from :data:`CATALOGUE`.
PRESET_SOURCES: types.MappingProxyType = types.MappingProxyType({name: e.source for name, e in CATALOGUE.items()})


def preset(name: str) -> VehicleParams:
    """The preset vehicle called ``name`` (a key of :data:`PRESETS`)."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown vehicle preset {name!r}; expected one of {sorted(PRESETS)}") from None


def handling_summary(params: VehicleParams) -> dict:
    """K_us [rad/g and deg/g, and deg of steering wheel per g] and the speed that goes
    with it: ``("characteristic", v)`` for understeer, ``("critical", v)`` for
    oversteer, ``("neutral", inf)`` when |K_us| is below NEUTRAL_STEER_TOLERANCE."""
    k = params.understeer_gradient
    if params.neutral_steer:  # |K_us| < NEUTRAL_STEER_TOLERANCE
        kind, speed = "neutral", math.inf
    elif k > 0.0:
        kind, speed = "characteristic", params.characteristic_speed
    else:
        kind, speed = "critical", params.critical_speed
    return {"kus_rad_per_g": k, "kus_deg_per_g": math.degrees(k),
            "kus_steering_wheel_deg_per_g": params.steering_ratio * math.degrees(k),
            "speed_kind": kind, "speed": speed}


def preset_table() -> str:
    """The Markdown table of the presets that docs/vehicles.md quotes (exactly what ``main`` prints)."""
    lines = ["| preset | m [kg] | Izz [kg m^2] | a / b [m] | C_alpha f / r [kN/rad] | mu | B | "
             "i_s | h [m] | K_us [deg/g] | K_us [deg SW/g] | speed [m/s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, p in PRESETS.items():
        h = handling_summary(p)
        speed = "neutral steer" if h["speed_kind"] == "neutral" else f"{h['speed_kind']} {h['speed']:.1f}"
        k_deg = 0.0 if h["speed_kind"] == "neutral" else h["kus_deg_per_g"]
        k_wheel = 0.0 if h["speed_kind"] == "neutral" else h["kus_steering_wheel_deg_per_g"]
        lines.append(
            f"| `{name}` | {p.mass:,.0f} | {p.yaw_inertia:,.0f} | {p.a:.3f} / {p.b:.3f} | "
            f"{p.cornering_stiffness_front / 1e3:.1f} / {p.cornering_stiffness_rear / 1e3:.1f} | "
            f"{p.mu:g} | {p.shape_factor:g} | {p.steering_ratio:g} | {p.cg_height:.3f} | "
            f"{k_deg:.3f} | {k_wheel:.1f} | {speed} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    argparse.ArgumentParser(prog="python -m bicycle_env.vehicle", formatter_class=HelpFormatter,
                            description="Print the presets' table (as docs/vehicles.md quotes it) and their sources."
                            ).parse_args(argv)
    print(preset_table())
    print()
    for name, source in PRESET_SOURCES.items():
        print(f"{name}: {source}")

