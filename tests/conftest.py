"""Shared fixtures: seeded random subjects and states, the default model, a verbose comparison."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

import exo_pin
from exo_pin.model.parameters import LegParameters


def assert_close(
    actual: object,
    expected: object,
    *,
    atol: float,
    rtol: float = 0.0,
    what: str = "value",
    context: str = "",
) -> None:
    """Assert ``|actual - expected| <= atol + rtol |expected|``; on failure print both values."""
    a, e = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    if a.shape == e.shape and np.allclose(a, e, rtol=rtol, atol=atol):
        return
    diff = np.abs(a - e).max() if a.shape == e.shape else float("nan")
    with np.printoptions(precision=15, suppress=False):
        raise AssertionError(
            f"{what} differs (atol={atol:g}, rtol={rtol:g}, max |diff|={diff:.3e})"
            f"{' at ' + context if context else ''}\n"
            f"  actual   {a.shape}:\n{a}\n  expected {e.shape}:\n{e}"
        )


def random_leg(rng: np.random.Generator, name: str = "random") -> LegParameters:
    """A physically valid but otherwise random leg (masses, lengths, COM and gyration fractions)."""
    l_t, l_s = rng.uniform(0.25, 0.6, 2)
    com_t, com_s = rng.uniform(0.25, 0.75, 2)
    gyr_t, gyr_s = rng.uniform(0.15, 0.45, 2)
    m_t, m_s = rng.uniform(2.0, 20.0), rng.uniform(1.0, 12.0)
    return LegParameters(
        m_t=m_t,
        m_s=m_s,
        l_t=l_t,
        l_s=l_s,
        l_ct=com_t * l_t,
        l_cs=com_s * l_s,
        I_t=m_t * (gyr_t * l_t) ** 2,
        I_s=m_s * (gyr_s * l_s) ** 2,
        name=name,
    )


@pytest.fixture(name="assert_close")
def assert_close_fixture() -> Callable[..., None]:
    """The comparison helper (prints actual and expected on failure)."""
    return assert_close


@pytest.fixture
def rng() -> np.random.Generator:
    """A freshly seeded generator (each test sees the same draws)."""
    return np.random.default_rng(20240607)


@pytest.fixture(scope="session")
def subjects() -> list[LegParameters]:
    """Six subjects: the default, two anthropometric ones and three fully random legs."""
    gen = np.random.default_rng(7)
    legs = [exo_pin.default_subject()]
    for mass, height in ((52.0, 1.58), (104.0, 1.93)):
        legs.append(exo_pin.subject_from_anthropometry(mass, height))
    legs += [random_leg(gen, name=f"random {i}") for i in range(3)]
    return legs


@pytest.fixture(scope="session")
def default_model() -> exo_pin.ExoLegModel:
    """The committed URDF, loaded once per session (read-only use)."""
    return exo_pin.load_model()
