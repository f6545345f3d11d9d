"""Parameter sets (presets), the WalkerParams pytree and host-side validation."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import presets
from jaxwalk.params import WalkerConfig, WalkerParams, describe
from jaxwalk.validate import validate

# The dimensional values of ../shared/params/PARAMETERS.md, as printed there (strings: the number of
# printed digits sets the tolerance, half a unit of the last digit). l_f: the document gives set A
# from the knee (and hip) and set B from the hip; WalkerParams measures it from the knee.
PRINTED = {
    "A": dict(
        M="5.50917",
        m_f="0.182875",
        I_f="0.000734275",
        L_f="0.16362",
        l_f_from_knee="0.113476",
        l_f_from_hip="0.0501442",
        m_t="0.0625415",
        I_t="0.00187428",
        L_t="0.43638",
        l_ty="0.241096",
        l_tx="0.0161024",
        k_knee="190.016",
        c_knee="5.615",
        R="0.12",
    ),
    "B": dict(
        M="3.07612",
        m_f="1.1646",
        I_f="0.00453326",
        L_f="0.161769",
        l_f_from_hip="0.0547314",
        m_t="0.320734",
        I_t="0.00821918",
        L_t="0.388231",
        l_ty="0.182878",
        l_tx="0.0205327",
        k_knee="175.54",
        c_knee="4.96639",
        R="0.11",
    ),
}
ROUNDING_SLACK = 1e-12  # [rel] float slack on top of half a unit of the last printed digit


def _value(p: WalkerParams, name: str) -> float:
    if name == "l_f_from_knee":
        return float(p.l_f)
    if name == "l_f_from_hip":
        return float(p.L_f - p.l_f)
    if name == "R":
        assert float(p.foot_a) == float(p.foot_b)  # the lab's foot is a circular arc
        return float(p.foot_a)
    return float(getattr(p, name))


@pytest.mark.parametrize("param_set", ["A", "B"])
def test_from_lab_factors_reproduces_parameters_md(param_set):
    p = presets.from_lab_factors(param_set)
    for name, text in PRINTED[param_set].items():
        decimals = len(text.split(".")[1]) if "." in text else 0
        half_unit = 0.5 * 10.0**-decimals
        value = _value(p, name)
        assert abs(value - float(text)) <= half_unit * (1 + ROUNDING_SLACK), f"{name}: {value} vs {text}"


def test_default_is_set_a_at_minus_one_degree():
    p, a = presets.default_params(), presets.from_lab_factors("A")
    assert float(p.slope) == pytest.approx(math.radians(-1.0))
    for f in dataclasses.fields(p):
        np.testing.assert_array_equal(getattr(p, f.name), getattr(a, f.name))


def test_walker_params_is_a_pytree_of_all_fields():
    p = presets.from_lab_factors("A")
    leaves = jax.tree_util.tree_leaves(p)
    assert len(leaves) == len(dataclasses.fields(WalkerParams))
    assert all(isinstance(x, jax.Array) and x.dtype == jnp.float64 for x in leaves)
    rebuilt = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(p), leaves)
    assert float(rebuilt.M) == float(p.M)
    # every field is documented (the `params` command prints these)
    assert len(describe().splitlines()) == len(dataclasses.fields(WalkerParams))


def test_vmap_over_a_batched_slope():
    p = presets.from_lab_factors("A")
    slopes = jnp.deg2rad(jnp.array([-0.5, -1.0, -2.0]))
    batched = dataclasses.replace(p, slope=slopes)
    in_axes = dataclasses.replace(jax.tree_util.tree_map(lambda _: None, p), slope=0)

    def downhill_gravity(q: WalkerParams):
        return q.g * jnp.sin(jnp.abs(q.slope)) * (q.M + 2 * (q.m_f + q.m_t))

    out = jax.vmap(downhill_gravity, in_axes=(in_axes,))(batched)
    expected = [float(downhill_gravity(p.replace(slope=s))) for s in slopes]
    np.testing.assert_allclose(out, expected, rtol=1e-15)


def test_replace_makes_float64_leaves():
    p = presets.from_lab_factors("A").replace(M=2, slope=-0.01)
    assert p.M.dtype == jnp.float64 and float(p.M) == 2.0


@pytest.mark.parametrize("param_set", ["A", "B"])
@pytest.mark.parametrize("knee", ["pin", "fourbar"])
def test_validate_accepts_built_in_sets(param_set, knee):
    p = presets.from_lab_factors(param_set)
    assert validate(p, WalkerConfig(knee=knee)) is p


@pytest.mark.parametrize(
    "changes, field",
    [
        (dict(m_t=-0.1), r"WalkerParams\.m_t\b"),  # negative mass
        (dict(L_t=0.0), r"WalkerParams\.L_t\b"),  # zero length
        (dict(I_f=float("nan")), r"WalkerParams\.I_f\b"),
        (dict(k_knee=float("inf")), r"WalkerParams\.k_knee\b"),
        (dict(slope=math.radians(-40.0)), r"WalkerParams\.slope\b"),
        (dict(l_f=0.2), r"WalkerParams\.l_f\b"),  # l_f > L_f = 0.164 m
        (dict(b4=0.00768), "b3 = b4"),  # b4 = b3: the four-bar cannot assemble at phi = 0
        (dict(b1=0.01, b2=0.01), "b1 \\+ b2"),  # links too short for P2P4 at large phi
        (dict(foot_coeffs=[0.0, 0.0, -0.12, 0.0, 0.0]), "foot_coeffs"),  # h'' = -0.24 < -h
    ],
)
def test_validate_names_the_bad_field(changes, field):
    p = presets.from_lab_factors("A")
    with pytest.raises(ValueError, match=field):
        validate(p.replace(**changes), WalkerConfig(knee="fourbar"))


def test_pin_knee_skips_the_four_bar_check():
    p = presets.from_lab_factors("A").replace(b4=0.00768)
    validate(p, WalkerConfig(knee="pin"))


def test_walker_config_rejects_unknown_knee():
    with pytest.raises(ValueError, match="knee"):
        WalkerConfig(knee="hinge")
