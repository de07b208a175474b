"""Shape-memory-alloy two-bar (von Mises) truss: constitutive law, kinematics, dynamics.

Symbols follow the paper (Heroncio, dos Santos, Bessa, de Paula, Savi, "A fuzzy feedback
linearization scheme applied to vibration control of a smart structure"):

* polynomial constitutive law (eq. stress):  sigma = a1 (T - T_M) eps - a2 eps^3 + a3 eps^5
* kinematics (eq. strain):                   eps = cos(phi0)/cos(phi) - 1 = L/L0 - 1
* dimensional equation of motion (eq. motion2), with L = sqrt(X^2 + B^2)
* nondimensional form, x = X/L0, b = B/L0, tau = omega0 t:

      x'' = gamma sin(Omega tau) - xi x' - g(x) + u,
      g(x) = x sigma_bar(eps) / r,   r = sqrt(x^2 + b^2),  eps = r - 1,
      sigma_bar(eps) = (theta - 1) eps - alpha2 eps^3 + alpha3 eps^5.

  Expanded, g(x) = x {[(theta-1) - 3 alpha2 + 5 alpha3] + [-(theta-1) + alpha2 - alpha3]/r
  + [3 alpha2 - 10 alpha3] r + [-alpha2 + 10 alpha3] r^2 - 5 alpha3 r^3 + alpha3 r^4}, which is
  eq. motion2 divided by m L0 omega0^2. The printed eq. motion3 has the r^2 term with the wrong
  sign (it reads +[-alpha2 + 10 alpha3] r^2 inside x{...} where -[...] follows from motion2).

``u`` is the nondimensional control force (the actuator force divided by m L0 omega0^2).

Every function of the dynamics is written once, in plain arithmetic, and takes floats or numpy
arrays alike (the batch engine passes arrays of shape (M,)): +, -, *, / and the square root are
correctly rounded in both, so a scenario of a batch reproduces the scalar call to the last bit.
"""

from dataclasses import dataclass
import math
from typing import List, Tuple

import numpy as np

from truss_plant.core.divergence import BOUND_TEXT, state_within_bound
from truss_runtime.params import DOUBLE, DOUBLE_ARRAY, ParameterError, ParamSpec, validate


def sqrt(value):
    """Return the square root of a float (math.sqrt) or of an array element-wise (numpy.sqrt).

    Both are IEEE correctly rounded, so they agree bit for bit; math.sqrt is the fast path of
    the scalar core.
    """
    return np.sqrt(value) if isinstance(value, np.ndarray) else math.sqrt(value)


@dataclass(frozen=True)
class TrussParams:
    """Nondimensional truss parameters (paper symbols).

    theta = T/T_M; gamma = P0/(m L0 omega0^2) forcing amplitude; omega = Omega = w/omega0
    forcing frequency; xi = c/(m omega0) damping; b = B/L0 = cos(phi0); alpha2 = a2/(a1 T_M);
    alpha3 = a3/(a1 T_M).
    """

    theta: float
    gamma: float
    omega: float
    xi: float
    b: float
    alpha2: float
    alpha3: float


def stress(eps, theta, alpha2, alpha3):
    """Return the nondimensional stress sigma_bar(eps) = sigma / (a1 T_M) (eq. stress).

    Parameters
    ----------
    eps, theta, alpha2, alpha3 : float or ndarray
        Bar strain and the truss parameters of :class:`TrussParams`.

    Returns
    -------
    float or ndarray
        sigma_bar = (theta - 1) eps - alpha2 eps^3 + alpha3 eps^5.
    """
    e2 = eps * eps
    return eps * ((theta - 1.0) + e2 * (-alpha2 + alpha3 * e2))


def free_energy_density(eps, theta, alpha2, alpha3):
    """Return the nondimensional free energy psi(eps), with d psi / d eps = sigma_bar(eps).

    Parameters
    ----------
    eps, theta, alpha2, alpha3 : float or ndarray
        Bar strain and the truss parameters, as for :func:`stress`.

    Returns
    -------
    float or ndarray
        psi = (theta - 1) eps^2 / 2 - alpha2 eps^4 / 4 + alpha3 eps^6 / 6.
    """
    e2 = eps * eps
    return e2 * (0.5 * (theta - 1.0) + e2 * (-0.25 * alpha2 + alpha3 * e2 / 6.0))


def strain(x, b):
    """Return the bar strain eps = L/L0 - 1 = sqrt(x^2 + b^2) - 1 (eq. strain).

    Parameters
    ----------
    x, b : float or ndarray
        Displacement X/L0 and horizontal bar projection B/L0 = cos(phi0).

    Returns
    -------
    float or ndarray
        eps, with cos(phi) = b/r and r = sqrt(x^2 + b^2).
    """
    return sqrt(x * x + b * b) - 1.0


def restoring_force(x, theta, alpha2, alpha3, b):
    """Return the nondimensional restoring force g(x) of both bars (vertical part).

    g(x) = x sigma_bar(eps) / r with r = sqrt(x^2 + b^2), eps = r - 1 (eq. strain) and
    sigma_bar of :func:`stress`. The single definition of g: the plant, the controller's
    g_hat, the batch engine, the chaos indicators and the bench's solve_ivp right-hand side
    all call it.

    Parameters
    ----------
    x, theta, alpha2, alpha3, b : float or ndarray
        Displacement X/L0 and the truss parameters of :class:`TrussParams`.

    Returns
    -------
    float or ndarray
        g(x), in units of m L0 omega0^2.
    """
    r = sqrt(x * x + b * b)
    return x * stress(r - 1.0, theta, alpha2, alpha3) / r


def restoring_force_and_stiffness(x, theta, alpha2, alpha3, b):
    """Return the restoring force g(x) and the tangent stiffness dg/dx of the truss.

    dg/dx = sigma_bar/r + x (sigma_bar' x/r)/r - x sigma_bar x/r^3 (dr/dx = x/r), with
    sigma_bar' = (theta - 1) - 3 alpha2 eps^2 + 5 alpha3 eps^4. Powers are written as
    products so that floats and arrays agree to the last bit.

    Parameters
    ----------
    x, theta, alpha2, alpha3, b : float or ndarray
        Displacement X/L0 and the truss parameters of :class:`TrussParams`.

    Returns
    -------
    tuple
        (g(x), dg/dx), each a float or an array like ``x``.
    """
    r = sqrt(x * x + b * b)
    eps = r - 1.0
    sig = stress(eps, theta, alpha2, alpha3)
    e2 = eps * eps
    dsig = (theta - 1.0) - 3.0 * alpha2 * e2 + 5.0 * alpha3 * (e2 * e2)
    return x * sig / r, sig / r + x * (dsig * x / r) / r - x * sig * x / (r * r * r)


def restoring_force_stiffness(x, theta, alpha2, alpha3, b):
    """Return the tangent stiffness dg/dx (:func:`restoring_force_and_stiffness`)."""
    return restoring_force_and_stiffness(x, theta, alpha2, alpha3, b)[1]


def potential(x, theta, alpha2, alpha3, b):
    """Return the potential V(x) = psi(eps(x)) of the truss, with dV/dx = g(x).

    Parameters
    ----------
    x, theta, alpha2, alpha3, b : float or ndarray
        Displacement X/L0 and the truss parameters of :class:`TrussParams`.

    Returns
    -------
    float or ndarray
        V(x) (:func:`free_energy_density` of :func:`strain`).
    """
    return free_energy_density(strain(x, b), theta, alpha2, alpha3)


def equation_of_motion(forcing, x, x_dot, u, p):
    """Return the acceleration x'' = forcing - xi x' - g(x) + u of the truss.

    The one right-hand side of the nondimensional equation of motion, with the excitation
    gamma sin(Omega tau) already evaluated (:func:`excitation`).

    Parameters
    ----------
    forcing, x, x_dot, u : float or ndarray
        gamma sin(Omega tau) at the time of the state, the state (displacement x = X/L0 and
        velocity dx/dtau) and the nondimensional control force.
    p : TrussParams or PlantBatch
        Holds xi, theta, alpha2, alpha3 and b (floats, or arrays of shape (M,)).

    Returns
    -------
    float or ndarray
        x'' = d^2 x / dtau^2.
    """
    return forcing - p.xi * x_dot - restoring_force(x, p.theta, p.alpha2, p.alpha3, p.b) + u


def acceleration(tau, x, x_dot, u, p):
    """Return x'' = gamma sin(Omega tau) - xi x' - g(x) + u at time ``tau``.

    Parameters
    ----------
    tau, x, x_dot, u : float or ndarray
        Time omega0 t, state (x, dx/dtau) and control force, as for :func:`equation_of_motion`.
    p : TrussParams or PlantBatch
        Truss parameters, gamma and Omega included.

    Returns
    -------
    float or ndarray
        x'' = d^2 x / dtau^2.
    """
    return equation_of_motion(excitation(tau, p), x, x_dot, u, p)


def excitation(tau, p):
    """Return the excitation gamma sin(Omega tau), with libm's sin (``math.sin``).

    Parameters
    ----------
    tau : float or ndarray
        One time (shared by a batch: ``p.gamma`` may be an array) or an array of times (then
        one ``math.sin`` each, so that a trajectory's excitation is the plant's, bit for bit).
    p : TrussParams or PlantBatch
        Holds gamma and omega (Omega).

    Returns
    -------
    float or ndarray
        gamma sin(Omega tau).
    """
    if isinstance(tau, np.ndarray):
        return p.gamma * np.array([math.sin(p.omega * t) for t in tau.tolist()])
    return p.gamma * math.sin(p.omega * tau)


def unforced_equilibria(theta: float, alpha2: float, alpha3: float,
                        b: float) -> List[Tuple[float, bool]]:
    """Return the equilibria of the unforced, uncontrolled truss, ascending in x.

    g(x) = 0 at x = 0 and where sigma_bar(eps) = 0: eps = 0 (x^2 = 1 - b^2) and
    eps^2 = [alpha2 +- sqrt(alpha2^2 - 4 alpha3 (theta - 1))] / (2 alpha3), with
    x^2 = (1 + eps)^2 - b^2. An equilibrium is stable where dg/dx > 0.

    Parameters
    ----------
    theta, alpha2, alpha3, b : float
        Truss parameters (:class:`TrussParams`).

    Returns
    -------
    list of (float, bool)
        (x, stable) for each equilibrium.
    """
    eps_values = [0.0]
    disc = alpha2 * alpha2 - 4.0 * alpha3 * (theta - 1.0)
    if disc >= 0.0:
        for sign in (1.0, -1.0):
            e2 = (alpha2 + sign * math.sqrt(disc)) / (2.0 * alpha3)
            if e2 > 0.0:
                eps_values += [math.sqrt(e2), -math.sqrt(e2)]
    xs = {0.0}
    for eps in eps_values:
        x2 = (1.0 + eps) ** 2 - b * b
        if 1.0 + eps > 0.0 and x2 > 0.0:
            xs.update((math.sqrt(x2), -math.sqrt(x2)))
    return [(x, restoring_force_stiffness(x, theta, alpha2, alpha3, b) > 0.0)
            for x in sorted(xs)]


PLANT_PARAMS = [
    ParamSpec('theta', DOUBLE, 0.69, 'Nondimensional temperature T/T_M.',
              minimum=0.0, exclusive_minimum=True, read_only=True, symbol='θ'),
    ParamSpec('gamma', DOUBLE, 0.020,
              'Forcing amplitude P0/(m L0 omega0^2) of gamma sin(Omega tau).',
              minimum=0.0, read_only=True, symbol='γ'),
    ParamSpec('omega', DOUBLE, 0.5, 'Forcing frequency Omega = w/omega0; also sets the step '
              'h = pi/(plant_rate_factor Omega).',
              minimum=0.0, exclusive_minimum=True, read_only=True, symbol='Ω'),
    ParamSpec('xi', DOUBLE, 0.05, 'Viscous damping c/(m omega0).',
              minimum=0.0, read_only=True, symbol='ξ'),
    ParamSpec('b', DOUBLE, 0.866, 'Horizontal bar projection B/L0 = cos(phi0).',
              minimum=0.0, maximum=1.0, exclusive_minimum=True, read_only=True, symbol='b'),
    ParamSpec('alpha2', DOUBLE, 1.240e2, 'Material constant a2/(a1 T_M).',
              minimum=0.0, read_only=True, symbol='α2'),
    ParamSpec('alpha3', DOUBLE, 1.450e4, 'Material constant a3/(a1 T_M).',
              minimum=0.0, exclusive_minimum=True, read_only=True, symbol='α3'),
    ParamSpec('initial_state', DOUBLE_ARRAY, [0.3, 0.0], 'Initial state [x, dx/dtau].', length=2,
              check=state_within_bound, check_text='within the divergence bound ' + BOUND_TEXT,
              read_only=True, symbol='x(0)'),
    ParamSpec('plant_rate_factor', DOUBLE, 1000.0, 'Plant samples per unit tau are '
              'plant_rate_factor*Omega/pi (RK4 step h = pi/(plant_rate_factor Omega)).',
              minimum=0.0, exclusive_minimum=True, read_only=True),
]


@dataclass(frozen=True)
class PlantConfig:
    """Everything the simulated plant needs: the truss, its initial state and its step."""

    truss: TrussParams
    initial_state: Tuple[float, float]
    plant_rate_factor: float

    @property
    def step_size(self) -> float:
        """RK4 step h = pi / (plant_rate_factor Omega) in units of tau."""
        return math.pi / (self.plant_rate_factor * self.truss.omega)

    def steps_for_periods(self, periods: float) -> int:
        """Return the number of plant steps covering ``periods`` forcing periods 2 pi / Omega.

        Parameters
        ----------
        periods : float
            Number of forcing periods; positive and finite.

        Returns
        -------
        int
            round(2 periods plant_rate_factor).

        Raises
        ------
        ValueError
            If ``periods`` is not positive and finite.
        """
        if not (periods > 0 and math.isfinite(periods)):
            raise ValueError(f'periods = {periods!r} must be a positive finite number')
        return int(round(periods * 2.0 * self.plant_rate_factor))

    def as_dict(self) -> dict:
        """Return the ``truss_plant`` parameter dict of this configuration."""
        d = {k: getattr(self.truss, k) for k in self.truss.__dataclass_fields__}
        d.update(initial_state=list(self.initial_state),
                 plant_rate_factor=self.plant_rate_factor)
        return d

    @classmethod
    def from_dict(cls, values: dict) -> 'PlantConfig':
        """Build a configuration from a ``truss_plant`` parameter dict.

        Parameters
        ----------
        values : dict
            Parameters named in :data:`PLANT_PARAMS`; missing ones take their defaults.

        Returns
        -------
        PlantConfig
            The configuration; :func:`validate` raises ParameterError for a value of the
            wrong type or out of range.
        """
        v = validate(PLANT_PARAMS, values, owner='truss_plant')
        truss = TrussParams(**{k: v[k] for k in
                               ('theta', 'gamma', 'omega', 'xi', 'b', 'alpha2', 'alpha3')})
        return cls(truss, tuple(v['initial_state']), v['plant_rate_factor'])


def decimation(plant_rate_factor: float, control_rate_factor: float) -> int:
    """Return the number of plant steps per control sample.

    Parameters
    ----------
    plant_rate_factor, control_rate_factor : float
        Samples per half forcing period pi/Omega of the plant and of the controller.

    Returns
    -------
    int
        plant_rate_factor / control_rate_factor, a whole number >= 1.

    Raises
    ------
    ParameterError
        For ``control_rate_factor``, if the ratio is not a whole number >= 1.
    """
    ratio = plant_rate_factor / control_rate_factor
    if not math.isfinite(ratio) or round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ParameterError('control_rate_factor', control_rate_factor,
                             f'plant_rate_factor / control_rate_factor = {plant_rate_factor:g} '
                             f'/ {control_rate_factor:g} = {ratio:g} must be a whole number '
                             '>= 1')
    return int(round(ratio))
