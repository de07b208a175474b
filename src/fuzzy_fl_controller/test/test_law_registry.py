"""The registry's checks of a law class: what a plugin may and may not declare."""

import pytest

from fuzzy_fl_controller.core.laws import ControlLaw, LawStep, registry
from fuzzy_fl_controller.core.laws.peers import Pid
from truss_runtime.params import DOUBLE, ParamSpec


class Good(ControlLaw):
    PARAMS = (ParamSpec('kp', DOUBLE, 1.0, 'A gain.'),)
    TERMS = ('p',)

    def step(self, x, x_dot):
        return LawStep(0.0, 0.0, 0.0, 0.0)


class SubclassOfABuiltin(Pid):
    """A plugin built on pid: it inherits pid's KERNEL, which would run pid's compiled code."""


class TwiceNamed(Good):
    PARAMS = (ParamSpec('kp', DOUBLE, 1.0, 'A gain.'), ParamSpec('kp', DOUBLE, 2.0, 'Again.'))


class StringTerms(Good):
    TERMS = 'switching'


class NoStep(ControlLaw):
    pass


def test_a_good_law_passes_and_the_registry_is_read_only():
    registry.check_law('good', Good, 'test')
    with pytest.raises(TypeError):
        registry.registered()['good'] = Good


@pytest.mark.parametrize('name, cls, match', [
    ('mine', SubclassOfABuiltin, 'KERNEL is for the built-in laws'),
    ('mine', TwiceNamed, 'names a parameter twice: kp'),
    ('mine', StringTerms, 'TERMS must be a list or tuple'),
    ('mine', NoStep, 'has no step'),
    ('mine', object, 'is not a subclass'),
    ('My-Law', Good, 'must be lower case'),
])
def test_a_law_the_controller_cannot_use_is_refused_naming_why(name, cls, match):
    with pytest.raises(registry.PluginError, match=match):
        registry.check_law(name, cls, 'entry point test:Law')
