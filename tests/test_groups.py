"""Particle groups in scene files: declared lists, ``group:`` tags, names on effects, errors."""

import numpy as np
import pytest

import particlesim
from particlesim.config.errors import SceneError
from tests.conftest import scene_text

SCENE = """
duration: 0.1
h: 0.01
groups:
  stars: [0, 1]
  tagged: [2]
particles:
  - {position: [-0.5, 0.0], velocity: [0.0, -0.7], mass: 1.0}
  - {position: [0.5, 0.0], velocity: [0.0, 0.7], mass: 1.0}
  - {position: [3.0, 0.0], velocity: [0.0, 0.8], mass: 1.0e-6, group: [dust, tagged]}
  - generate:
      count: 20
      seed: 2
      position: {distribution: ball, center: [0, 0], radius: 8}
      mass: 1.0e-6
      group: dust
      charge: 0.5
forces:
  - {type: nbody, sources: stars}
  - {type: drag, k: 0.1, particles: dust}
  - {type: coulomb, particles: dust, softening: 0.1}
colliders:
  - {type: sphere, center: [0, 0], radius: 20, inside: true, particles: dust}
"""


def test_groups_from_lists_and_tags():
    setup = particlesim.load(scene_text(SCENE), text=True)
    assert setup.groups["stars"].tolist() == [0, 1]
    assert setup.groups["dust"].tolist() == list(range(2, 23))
    assert setup.groups["tagged"].tolist() == [2]  # declared and tagged: one set
    nbody, drag, coulomb = setup.system.forces
    assert nbody.kernel.sources.tolist() == [0, 1] and nbody.kernel.receivers is None
    assert drag.idx.tolist() == list(range(2, 23))
    assert coulomb.kernel.n_recv == 20  # particle 2 has no charge
    assert setup.system.post_step[0].idx.tolist() == list(range(2, 23))


def test_test_particles_feel_the_sources_and_exert_nothing():
    setup = particlesim.load(scene_text(SCENE), text=True)
    x = setup.state.y[0]
    F = setup.system.forces[0].force(x, 0 * x)
    # the stars feel only each other: G m m / d^2 = 1, toward each other
    np.testing.assert_allclose(F[:, :2], [[1.0, -1.0], [0.0, 0.0]], rtol=1e-12, atol=1e-15)
    # a test particle at r: G m (2 stars) / r^2, all of it from the stars
    r = x[:, 2:3] - x[:, :2]
    want = -(1e-6 * r / np.linalg.norm(r, axis=0) ** 3).sum(axis=1)
    np.testing.assert_allclose(F[:, 2], want, rtol=1e-12)


@pytest.mark.parametrize(
    ("edit", "where", "message"),
    [
        (("sources: stars", "sources: starz"), "forces[0].sources", "unknown group 'starz'"),
        (
            ("particles: dust}\n  - {type: coulomb", "particles: [0, 99]}\n  - {type: coulomb"),
            "forces[1].particles[1]",
            "out of range",
        ),
        (("stars: [0, 1]", "stars: [0, 40]"), "groups.stars[1]", "out of range"),
        (("stars: [0, 1]", "stars: [1, 1]"), "groups.stars[1]", "listed twice"),
        (
            ("inside: true, particles: dust", "inside: true, particles: dusty"),
            "colliders[0].particles",
            "did you mean 'dust'",
        ),
    ],
)
def test_bad_selection_is_located(edit, where, message, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(scene_text(SCENE).replace(*edit))
    with pytest.raises(SceneError) as info:
        particlesim.load(str(path))
    (problem,) = info.value.problems
    text = str(problem)
    assert text.startswith(f"{path}:") and problem.line is not None
    assert where in text and message in text


def test_bad_selection_on_the_cli_is_exit_3(tmp_path):
    from typer.testing import CliRunner

    from particlesim.cli.app import app

    path = tmp_path / "bad.yaml"
    path.write_text(scene_text(SCENE).replace("sources: stars", "sources: nope"))
    res = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "o")])
    assert res.exit_code == 3 and "forces[0].sources: unknown group 'nope'" in res.stderr
    assert "Traceback" not in res.output and not (tmp_path / "o").exists()


def test_binary_star_scene_stars_keep_their_circular_orbit():
    # test particles exert nothing: the stars move on the two-body circle, omega = sqrt(G M / a^3)
    from tests.conftest import CONFIGS

    setup = particlesim.load(
        str(CONFIGS / "binary_star.yaml"), overrides={"solver": "rk4", "h": 0.01, "duration": 2.0}
    )
    st = setup.make_stepper()
    st.advance(200)
    w = np.sqrt(2.0)
    want = 0.5 * np.array([np.cos(w * 2.0), np.sin(w * 2.0)])
    np.testing.assert_allclose(st.y[0][:, 1], want, atol=1e-9)  # rk4: (h w)^4 w t / 120 ~ 1e-10
    np.testing.assert_allclose(st.y[0][:, 0], -want, atol=1e-9)
    # a test particle of the outer ring stays near its circle (r = 4) over this time
    r = np.linalg.norm(st.y[0][:, -1])
    assert abs(r - 4.0) < 0.05
