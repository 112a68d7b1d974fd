"""Rules with one owner each (issue 20 item 3): every entry point gives the owner's answer and
message for the ``phi`` name, the IMU array check and the timestamp policy."""

import numpy as np
import pytest

import eskf
from eskf.config import ConfigError, config_from_mapping
from eskf.discretize import phi_matrix, phi_order

NOISE = eskf.ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)
IMU = {
    "gyroscope_noise_density": 1.6968e-4,
    "gyroscope_random_walk": 1.9393e-5,
    "accelerometer_noise_density": 2.0e-3,
    "accelerometer_random_walk": 3.0e-3,
    "update_rate": 200,
}


@pytest.mark.parametrize(("name", "order"), [("expm", 0), ("taylor1", 1), ("taylor12", 12)])
def test_phi_order_of_the_valid_names(name, order):
    assert phi_order(name) == order
    eskf.Propagator(eskf.LocalFrame(), NOISE, phi=name)  # accepted everywhere
    assert config_from_mapping({"imu": IMU, "propagation": {"phi": name}}).propagation.phi == name


@pytest.mark.parametrize("name", ["taylor", "taylor0", "taylorx", "taylor+3", "taylor\u0663", "Expm", "pade", 3, None])
def test_phi_names_refused_alike_by_every_entry_point(name):
    with pytest.raises(ValueError, match=r"unknown phi .*expected 'expm' or 'taylorN' with N >= 1") as owner:
        phi_order(name)
    if isinstance(name, str):
        with pytest.raises(ValueError) as prop:
            eskf.Propagator(eskf.LocalFrame(), NOISE, phi=name)
        assert str(prop.value) == str(owner.value)
        with pytest.raises(ValueError) as direct:
            phi_matrix(np.zeros((15, 15)), 0.1, name)
        assert str(direct.value) == str(owner.value)
    with pytest.raises(ConfigError, match="propagation.phi"):
        config_from_mapping({"imu": IMU, "propagation": {"phi": name}})
