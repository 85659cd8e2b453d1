"""Parameters: defaults of docs/model.md, and every invalid value refused with its field named."""

import math

import pytest

from model import Body, Fin, FishParams, Fluid, Gait, Numerics, Options, ParameterError, Servo
from model.body import body_constants, lamb_k_factors
from model.params import DEG
from model.servos import check_gait


def test_defaults_are_the_papers_and_model_md():
    p = FishParams()
    assert p.fluid.density_kg_m3 == 1000.0
    assert p.body.length_m == 0.245 and p.body.diameter_m == 0.096
    assert p.fin.span_m == 0.09 and p.fin.chord_m == 0.05 and p.fin.pivot_to_tip_m == 0.10
    g = Gait()
    assert (g.freq_hz, g.tr_pwr, g.tr_rec) == (1.0, 0.3, 0.5)
    assert g.gamma1_rad == pytest.approx(math.pi / 2) and g.beta_pwr_rad == pytest.approx(math.pi / 2)
    bc = body_constants(p)
    assert bc.mass_kg == pytest.approx(1.182, abs=5e-4)
    assert bc.yaw_inertia_kg_m2 == pytest.approx(0.00409, abs=5e-6)
    # eq 5 as printed is twice the displaced mass of the ellipsoid
    assert bc.added_mass_x_kg == pytest.approx(2 * bc.mass_kg)


def test_lamb_factors_for_this_slenderness():
    k1, k2, k_rot = lamb_k_factors(0.245, 0.096)
    assert k1 == pytest.approx(0.15, abs=0.01)
    assert k2 == pytest.approx(0.77, abs=0.01)
    assert k_rot == pytest.approx(0.38, abs=0.01)
    assert lamb_k_factors(0.1, 0.1) == (0.5, 0.5, 0.0)  # a sphere


def test_variants_are_named_by_their_flags():
    assert Options().name == "paper"
    assert Options.extended().name == "extended"
    assert Options(body_drag=True).name == "custom"
    assert FishParams.variant("extended").variant_name == "extended"
    with pytest.raises(ParameterError, match="paper"):
        Options.named("fancy")


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: Fin(span_m=-0.09), "Fin.span_m"),
        (lambda: Fin(span_m=float("nan")), "Fin.span_m"),
        (lambda: Fin(pivot_to_tip_m=0.05), "Fin.pivot_to_tip_m"),
        (lambda: Fluid(density_kg_m3=0), "Fluid.density_kg_m3"),
        (lambda: Body(diameter_m=0.5), "Body.diameter_m"),
        (lambda: Gait(freq_hz=0), "Gait.freq_hz"),
        (lambda: Gait(freq_hz=-1), "Gait.freq_hz"),
        (lambda: Gait(tr_pwr=0.6, tr_rec=0.5), "Gait.tr_rec"),
        (lambda: Gait(tr_pwr=float("nan")), "Gait.tr_pwr"),
        (lambda: Gait(gamma1_rad=2.0), "Gait.gamma1_rad"),
        (lambda: Servo(direction=0), "Servo.direction"),
        (lambda: Servo(min_deg=10, max_deg=5), "Servo.max_deg"),
        (lambda: Numerics(dt_s=0), "Numerics.dt_s"),
        (lambda: Numerics(n_elements=0), "Numerics.n_elements"),
        (lambda: Options(body_drag="yes"), "Options.body_drag"),
    ],
)
def test_invalid_values_name_the_field_and_the_range(make, field):
    with pytest.raises(ParameterError) as err:
        make()
    assert err.value.field == field
    assert field in str(err.value) and "must" in str(err.value)


def test_a_sweep_outside_the_servo_limits_is_refused():
    servos = FishParams().servos
    narrow = Servo(min_deg=-60, max_deg=60)
    tight = FishParams(servos=type(servos)(left=(Servo(), narrow, Servo()), right=servos.right)).servos
    with pytest.raises(ParameterError) as err:
        check_gait(Gait(), tight)
    assert err.value.field == "Gait.gamma1_rad"
    assert "L2" in str(err.value) and "[-60, 60]" in str(err.value)
    check_gait(Gait(gamma1_rad=60 * DEG), tight)


def test_a_gait_faster_than_the_servos_is_refused():
    with pytest.raises(ParameterError) as err:
        check_gait(Gait(freq_hz=3.0), FishParams().servos)
    assert err.value.field == "Gait.freq_hz" and "deg/s" in str(err.value)


def test_round_trip_through_plain_data():
    p = FishParams.variant("extended", fin=Fin(chord_m=0.06))
    again = FishParams.from_dict(p.to_dict())
    assert again == p
    with pytest.raises(ParameterError, match="FishParams.fin.wingspan"):
        FishParams.from_dict({"fin": {"wingspan": 1}})
    with pytest.raises(ParameterError, match="FishParams.fin.span_m"):
        FishParams.from_dict({"fin": {"span_m": "long"}})
