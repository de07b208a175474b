"""The controller: its parameters, and the one control law in use behind them.

:class:`ControllerConfig` holds the validated parameters: the shared ones (the model
estimates in f_hat, the set point, lambda, the control rate, the fuzzy partition and the
paper's rule parameters, the force limit) and every registered law's own (``LAW.PARAM``).
:class:`Controller` runs the law named by ``mode`` (:mod:`fuzzy_fl_controller.core.laws`)
at each control instant and saturates its force at ``force_limit``; a mode switch builds the
new law reset, any other change keeps the law's state. Nothing here imports rclpy.
"""

from dataclasses import dataclass, field
import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

from fuzzy_fl_controller.core import fuzzy
from fuzzy_fl_controller.core.control_law import saturate
from fuzzy_fl_controller.core.laws import registry
from truss_runtime.params import DOUBLE, DOUBLE_ARRAY, STRING, ParameterError, ParamSpec, validate
from truss_runtime.timing import CONTROL_RATE_FACTOR

PAPER_CENTERS = [-0.1, -0.05, -0.002, 0.002, 0.05, 0.1]
DEFAULT_OUTPUTS = [-0.05, -0.04, -0.025, 0.025, 0.04, 0.05]

SHARED_PARAMS = [
    ParamSpec('lambda', DOUBLE, 0.6, 'Bandwidth lambda; gains k0 = lambda^2, k1 = 2 lambda '
              '(the FL laws), the sliding surface s = e\' + lambda e (smc, fuzzy_smc).',
              minimum=0.0, exclusive_minimum=True, symbol='λ'),
    ParamSpec('alpha2_hat', DOUBLE, 1.0e2, 'Estimate of alpha2 used in f_hat.',
              minimum=0.0, read_only=True, symbol='α̂2'),
    ParamSpec('alpha3_hat', DOUBLE, 1.15e4, 'Estimate of alpha3 used in f_hat.',
              minimum=0.0, read_only=True, symbol='α̂3'),
    ParamSpec('theta', DOUBLE, 0.69, 'Estimate of theta = T/T_M used in f_hat.',
              minimum=0.0, exclusive_minimum=True, read_only=True, symbol='θ̂'),
    ParamSpec('b', DOUBLE, 0.866, 'Estimate of b = B/L0 used in f_hat.',
              minimum=0.0, maximum=1.0, exclusive_minimum=True, read_only=True, symbol='b̂'),
    ParamSpec('xi', DOUBLE, 0.05, 'Estimate of the damping xi used in f_hat.',
              minimum=0.0, read_only=True, symbol='ξ̂'),
    ParamSpec('omega', DOUBLE, 0.5, 'Forcing frequency Omega; sets the control period '
              'pi/(control_rate_factor Omega). Not used in f_hat.',
              minimum=0.0, exclusive_minimum=True, read_only=True, symbol='Ω'),
    ParamSpec('x_desired', DOUBLE_ARRAY, [0.68, 0.0], 'Set point [x_d, dx_d/dtau] '
              '(x_d\'\' = 0).', length=2, read_only=True, symbol='x_d'),
    CONTROL_RATE_FACTOR,
    ParamSpec('fuzzy_centers', DOUBLE_ARRAY, PAPER_CENTERS, 'Centres C_r of the fuzzy sets '
              'on s (trapezoids at the borders, triangles inside).', min_length=2,
              check=fuzzy.check_centers, check_text='strictly increasing',
              read_only=True, symbol='C'),
    ParamSpec('fuzzy_outputs', DOUBLE_ARRAY, DEFAULT_OUTPUTS, "Rule outputs D_hat_r "
              "(mode 'fuzzy'); one per centre.", symbol='D̂'),
    ParamSpec('adaptation_rate', DOUBLE, 50.0, "Adaptation gain vartheta of "
              "dD_hat_r/dtau = vartheta s psi_r (modes 'adaptive', 'fuzzy_smc').",
              minimum=0.0, symbol='ϑ'),
    ParamSpec('output_bound', DOUBLE, 0.05, "Projection bound D_max: |D_hat_r| <= D_max "
              "(modes 'adaptive', 'fuzzy_smc').", minimum=0.0, exclusive_minimum=True,
              symbol='D̂max'),
    ParamSpec('force_limit', DOUBLE, 10.0, 'Saturation |u| <= force_limit of the published '
              'force, for every law.', minimum=0.0, exclusive_minimum=True, symbol='u_max'),
]


def law_names() -> Tuple[str, ...]:
    """Return the registered law names, built-in first (:func:`laws.registry.names`)."""
    return registry.names()


def mode_spec(builtin_only: bool = False) -> ParamSpec:
    """Return the ``mode`` parameter: one of the registered laws (``builtin_only``: built-in)."""
    laws = registry.BUILTIN if builtin_only else registry.registered()
    return ParamSpec('mode', STRING, 'fuzzy', 'Control law: the name of a registered law '
                     '(docs/control_laws.md), ' + ', '.join(f"'{n}'" for n in laws)
                     + '. A switch starts the new law reset.', choices=tuple(laws))


def controller_params(builtin_only: bool = False) -> List[ParamSpec]:
    """Return the controller's parameters: ``mode``, the shared ones, every law's own.

    Parameters
    ----------
    builtin_only : bool
        Only the built-in laws (the docs tables); else the plugins' too (loads them).

    Raises
    ------
    fuzzy_fl_controller.core.laws.PluginError
        For a plugin that cannot be loaded.
    """
    return ([mode_spec(builtin_only)] + SHARED_PARAMS
            + registry.law_param_specs(builtin_only))


@dataclass(frozen=True)
class ControllerConfig:
    """Validated controller parameters (names as the ROS parameters; ``lam`` is lambda).

    ``law_values`` holds every registered law's own parameters, keyed ``LAW.PARAM``.
    """

    mode: str
    lam: float
    alpha2_hat: float
    alpha3_hat: float
    theta: float
    b: float
    xi: float
    omega: float
    x_desired: Tuple[float, float]
    control_rate_factor: float
    fuzzy_centers: Tuple[float, ...]
    fuzzy_outputs: Tuple[float, ...]
    adaptation_rate: float
    output_bound: float
    force_limit: float
    law_values: Dict[str, Any] = field(default_factory=dict, compare=True)

    @property
    def control_period(self) -> float:
        """Control sample period pi / (control_rate_factor Omega) in units of tau."""
        return math.pi / (self.control_rate_factor * self.omega)

    def law_params(self, name: Optional[str] = None) -> Dict[str, Any]:
        """Return law ``name``'s own parameters (default: the mode's), unprefixed."""
        return registry.own_values(name or self.mode, self.law_values)

    @classmethod
    def from_dict(cls, values: dict) -> 'ControllerConfig':
        """Build a configuration from a ``fuzzy_fl_controller`` parameter dict.

        Parameters
        ----------
        values : dict
            Parameters named in :func:`controller_params`; missing ones take their defaults.

        Returns
        -------
        ControllerConfig

        Raises
        ------
        ParameterError
            For a value of the wrong type or out of range, a mode that is not registered
            (the message lists those that are), or not one fuzzy output per centre.
        PluginError
            For a plugin that cannot be loaded.
        """
        specs = controller_params()
        v = validate(specs, values, owner='fuzzy_fl_controller')
        if len(v['fuzzy_outputs']) != len(v['fuzzy_centers']):
            raise ParameterError('fuzzy_outputs', v['fuzzy_outputs'],
                                 f"one output per centre ({len(v['fuzzy_centers'])} values, "
                                 'as many as fuzzy_centers)')
        shared = {s.name for s in SHARED_PARAMS} | {'mode'}
        args = {k: v[k] for k in shared if k != 'lambda'}
        args.update(lam=v['lambda'], x_desired=tuple(v['x_desired']),
                    fuzzy_centers=tuple(v['fuzzy_centers']),
                    fuzzy_outputs=tuple(v['fuzzy_outputs']),
                    law_values={k: v[k] for k in v if k not in shared})
        return cls(**args)

    def as_dict(self) -> dict:
        """Return the ROS parameter dict this configuration was built from."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__
             if k not in ('lam', 'law_values')}
        d['lambda'] = self.lam
        for k in ('x_desired', 'fuzzy_centers', 'fuzzy_outputs'):
            d[k] = list(d[k])
        d.update(self.law_values)
        return d


@dataclass(frozen=True)
class ControlOutput:
    """Everything one control sample computed (the controller status message's content).

    ``term_names`` and ``terms``: the law's own terms (``ControlLaw.TERMS``).
    """

    force: float
    force_unsaturated: float
    saturated: bool
    error: float
    error_dot: float
    s: float
    disturbance_estimate: float
    activations: List[float]
    rule_outputs: List[float]
    fault: str = ''           # why this is the safe command (see fuzzy_fl_controller.core.safety)
    term_names: Tuple[str, ...] = ()
    terms: Tuple[float, ...] = ()


class Controller:
    """Sampled controller: call :meth:`compute` once per control sample.

    Runs the law named by ``config.mode`` (``self.law``), built reset; a switch of mode
    builds the new law reset.
    """

    def __init__(self, config: ControllerConfig):
        self.config = config
        self.law = self._build_law(config)

    @staticmethod
    def _build_law(config: ControllerConfig):
        return registry.law_class(config.mode)(config, config.law_params())

    @classmethod
    def from_dict(cls, values: Optional[dict] = None) -> 'Controller':
        """Build a controller from a parameter dict (defaults are the paper's case).

        Parameters
        ----------
        values : dict, optional
            As for :meth:`ControllerConfig.from_dict`.

        Returns
        -------
        Controller
            Its law reset (D_hat(0) = 0 for 'adaptive' and 'fuzzy_smc', I = 0 for 'pid').
        """
        return cls(ControllerConfig.from_dict(values or {}))

    def reconfigure(self, **changes) -> None:
        """Apply validated changes: a new mode starts its law reset, else the state is kept.

        Parameters
        ----------
        **changes
            New values, keyed by ROS parameter name.

        Raises
        ------
        ParameterError
            If the changed configuration is invalid; the configuration is then unchanged.
        """
        merged = self.config.as_dict()
        merged.update(changes)
        config = ControllerConfig.from_dict(merged)
        if config.mode != self.config.mode:
            law = self._build_law(config)
        else:
            law = self.law
            law.configure(config, config.law_params())
        self.config, self.law = config, law

    @property
    def term_names(self) -> Tuple[str, ...]:
        """The names of the law's status terms (``ControlLaw.TERMS``)."""
        return tuple(self.law.TERMS)

    def rule_outputs(self) -> Sequence[float]:
        """Return the rule outputs D_hat the law uses now (zeros for a law without them)."""
        return self.law.rule_outputs()

    def compute(self, x: float, x_dot: float) -> ControlOutput:
        """Compute the control force for a sampled state; the law's state advances once.

        Parameters
        ----------
        x, x_dot : float
            Sampled state (x = X/L0, dx/dtau).

        Returns
        -------
        ControlOutput
            The saturated force u (|u| <= force_limit) and the terms it came from; the
            rule outputs are those used for this sample, before adaptation.
        """
        step = self.law.step(x, x_dot)
        u = step.force
        u_sat = saturate(u, self.config.force_limit)
        return ControlOutput(u_sat, u, u_sat != u, step.error, step.error_dot, step.s,
                             step.disturbance_estimate, list(step.activations),
                             list(step.rule_outputs), '', self.term_names, tuple(step.terms))
