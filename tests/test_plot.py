"""granrs.plot: the pictures draw the numbers they claim to draw.

Every test reads the data back from the matplotlib artists (segment endpoints,
line widths, colour values, line ordinates) and compares it with a quantity
computed here independently from the simulation (contact arrays, `granrs.stress_grid`,
`granrs.floor_stress_from_forces`), not with what the plotting code returned.
"""

from __future__ import annotations

import numpy as np
import pytest

import granrs
from granrs import plot

matplotlib = pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def sample():
    return granrs.prepare_sample(seed=2, n_bulk=200, n_floor=16, progress=False)


@pytest.fixture(scope="module")
def response(sample):
    return granrs.point_load(sample, 0.3 * sample.width, F0=7.0, progress=False)


def _min_image(d, width):
    return d - width * np.round(d / width)


def test_force_chain_segments_join_contacting_centres(sample):
    fc = plot.force_chains(sample)
    c = sample.contact_arrays()
    d, width = sample.mean_diameter, sample.width
    n_c = len(c["i"])
    # every contact once, plus the images of those across the periodic seam
    assert len(fc.segments) >= n_c
    assert np.array_equal(fc.pairs[:n_c], np.column_stack([c["i"], c["j"]]))
    # the artist holds exactly these segments
    drawn = np.array(fc.chains.get_segments())
    assert np.array_equal(drawn, fc.segments)
    # one end is centre i (wrapped into the box) ...
    pos = sample.positions
    a = drawn[:n_c, 0] * d
    assert np.allclose(a[:, 0], np.mod(pos[c["i"], 0], width), atol=1e-12)
    assert np.allclose(a[:, 1], pos[c["i"], 1], atol=1e-12)
    # ... and the segment's length is the centre distance R_i + R_j - overlap (minimum image):
    # an independent check that the other end is the nearest image of centre j
    length = np.hypot(*(drawn[:n_c, 1] - drawn[:n_c, 0]).T) * d
    r = sample.radius
    assert np.allclose(length, r[c["i"]] + r[c["j"]] - c["overlap"], rtol=0, atol=1e-9)
    # direction: from i towards j, i.e. along -n (n points from j to i)
    u = (drawn[:n_c, 1] - drawn[:n_c, 0]) * d / length[:, None]
    assert np.allclose(u, -np.column_stack([c["nx"], c["nz"]]), atol=1e-9)
    # the duplicated seam segments are shifted copies by exactly one width
    for k in range(n_c, len(drawn)):
        p = fc.pairs[k]
        orig = np.flatnonzero((fc.pairs[:n_c] == p).all(axis=1))[0]
        shift = (drawn[k] - drawn[orig]) * d
        assert np.allclose(np.abs(shift[:, 0]), width) and np.allclose(shift[:, 1], 0)


def test_force_chain_widths_are_proportional_to_force(sample):
    fc = plot.force_chains(sample, max_linewidth=4.0)
    c = sample.contact_arrays()
    n_c = len(c["i"])
    f = np.hypot(c["fx"], c["fz"])
    lw = np.asarray(fc.chains.get_linewidths())
    assert lw.shape == (len(fc.segments),)
    # width / |f| is one constant, and the strongest contact is drawn max_linewidth wide
    assert np.allclose(lw[:n_c], 4.0 * f / f.max(), rtol=1e-12)
    assert lw.max() == pytest.approx(4.0)
    assert np.allclose(lw[n_c:], 4.0 * np.hypot(*(np.array([c["fx"], c["fz"]])[:, _seam_pairs(fc, c)])) / f.max())


def _seam_pairs(fc, c):
    n_c = len(c["i"])
    idx = []
    for p in fc.pairs[n_c:]:
        idx.append(np.flatnonzero((np.column_stack([c["i"], c["j"]]) == p).all(axis=1))[0])
    return np.array(idx, dtype=int)


def test_force_chains_min_fraction_leaves_out_weak_contacts(sample):
    c = sample.contact_arrays()
    f = np.hypot(c["fx"], c["fz"])
    fc = plot.force_chains(sample, min_fraction=0.5)
    assert np.all(fc.forces > 0.5 * f.max())
    assert len(set(map(tuple, fc.pairs))) == int((f > 0.5 * f.max()).sum())


def test_floor_rattlers_and_loads_are_marked():
    # a scene built so that each kind of disk is known: 3 floor disks, one grain
    # resting on two of them (loaded from above at 30 degrees from the vertical), one
    # grain that touches nothing (a rattler)
    scene = granrs.Scene(width=12.0, gravity=1.0)
    scene.add_disks([1.0, 3.0, 9.0], [0.0, 0.0, 0.0], 1.0, fixed=True)
    scene.add_disks([2.0, 6.0], [1.40, 3.0], [0.75, 0.5])
    sim = granrs.Simulation(scene)
    sim.apply_force([3], 0.5, -np.sqrt(3) / 2)
    fc = plot.force_chains(sim)
    assert fc.rattlers.tolist() == [False, False, False, False, True]
    assert fc.loaded.tolist() == [False, False, False, True, False]
    faces = fc.disks.get_facecolor()[:5]
    floor_c, loaded_c, ratt_c = faces[0], faces[3], faces[4]
    assert np.allclose(faces[1], floor_c) and np.allclose(faces[2], floor_c)
    # three different colours, the floor darker than the grains
    assert not np.allclose(floor_c, loaded_c) and not np.allclose(floor_c, ratt_c) and not np.allclose(loaded_c, ratt_c)
    assert floor_c[:3].sum() < ratt_c[:3].sum()
    # the load arrow points along the applied force and ends on the disk's surface
    U, V = fc.loads.U[0], fc.loads.V[0]
    assert np.allclose(np.array([U, V]) / np.hypot(U, V), [0.5, -np.sqrt(3) / 2])
    off = fc.loads.get_offsets()[0]
    d = sim.mean_diameter
    tip = off + [U, V]
    assert np.hypot(*(tip * d - sim.positions[3])) == pytest.approx(0.75)


def _grid(sm):
    return sm.x, sm.z


def test_stress_map_colours_are_the_field(sample):
    w = sample.mean_diameter
    sm = plot.stress_map(sample, w, "zz")
    x, z = _grid(sm)
    s = granrs.stress_grid(sample, x, z, w)
    free = ~sample.fixed
    unit = sample.mass[free].mean() * sample.gravity / sample.mean_diameter
    colours = np.asarray(sm.mesh.get_array()).reshape(len(z), len(x))
    assert np.allclose(colours, s[..., 1, 1] / unit, rtol=1e-12, atol=0)
    # the map spans the pile: its weight shows as sigma_zz > 0 near the floor
    assert colours[: len(z) // 3].mean() > 0
    assert sm.colorbar is not None


@pytest.mark.parametrize("component", ["pressure", "shear", "xx", "xz"])
def test_stress_map_derived_fields(sample, component):
    w = 2 * sample.mean_diameter
    sm = plot.stress_map(sample, w, component, spacing=sample.mean_diameter)
    s = granrs.stress_grid(sample, sm.x, sm.z, w)
    sxx, szz, sxz = s[..., 0, 0], s[..., 1, 1], s[..., 0, 1]
    want = {"pressure": (sxx + szz) / 2, "shear": np.sqrt(((sxx - szz) / 2) ** 2 + sxz**2),
            "xx": sxx, "xz": sxz}[component]
    colours = np.asarray(sm.mesh.get_array()).reshape(len(sm.z), len(sm.x))
    assert np.allclose(colours * sm.unit, want, rtol=1e-12, atol=1e-15)


def test_stress_map_of_a_response_is_loaded_minus_unloaded(sample, response):
    w = sample.mean_diameter
    sm = plot.stress_map(response, w, "zz", reference=sample)
    s1 = granrs.stress_grid(response.sim, sm.x, sm.z, w)[..., 1, 1]
    s0 = granrs.stress_grid(sample, sm.x, sm.z, w)[..., 1, 1]
    colours = np.asarray(sm.mesh.get_array()).reshape(len(sm.z), len(sm.x))
    assert np.allclose(colours, (s1 - s0) / (7.0 / sample.width), rtol=1e-12, atol=1e-12)
    # diverging colours, centred on zero
    lo, hi = sm.mesh.get_clim()
    assert lo == -hi
    # the same from the loaded Simulation itself
    sm2 = plot.stress_map(response.sim, w, "zz", reference=sample)
    assert np.array_equal(np.asarray(sm2.mesh.get_array()), np.asarray(sm.mesh.get_array()))


def test_stress_map_rejects_bad_input(sample, response):
    with pytest.raises(ValueError, match="component"):
        plot.stress_map(sample, 1.0, "yy")
    with pytest.raises(ValueError, match="w = "):
        plot.stress_map(sample, -1.0)
    with pytest.raises(ValueError, match="reference"):
        plot.stress_map(response, 1.0)
    with pytest.raises(ValueError, match="granrs.Simulation"):
        plot.force_chains("not a packing")


def test_floor_profile_of_a_response(sample, response):
    d, width = sample.mean_diameter, sample.width
    w = np.array([0.5, 1.0, 4.0]) * d
    fp = plot.floor_profile(response, w)
    assert len(fp.lines) == 3
    x_load = response.meta["x"]
    for k, ln in enumerate(fp.lines):
        xd, y = ln.get_data()
        x_scene = np.mod(np.asarray(xd) * d + x_load, width)
        want = granrs.floor_stress_from_forces(response.x_floor, response.dfz, width, x_scene, w[k])
        assert np.allclose(np.asarray(y), want / (7.0 / width), rtol=1e-12, atol=1e-12)
        # x is measured from the load, over one period
        assert np.asarray(xd).min() == pytest.approx(-width / 2 / d)
        # the floor integral: the mean of the profile over the period in units of F0/l is the
        # floor's share of the load, -sum(dfz)/F0 (exact for the periodic Gaussian sampled
        # uniformly at 2,000 points; w >= d/2 is many samples wide)
        assert np.mean(y) == pytest.approx(-response.dfz.sum() / 7.0, rel=1e-9)
    # the floor carries the load: -sum(dfz) = F0 to the static tolerance (1e-4 <m>g per disk)
    assert -response.dfz.sum() == pytest.approx(7.0, rel=1e-2)


def test_floor_profile_of_a_state_and_of_a_difference(sample, response):
    d = sample.mean_diameter
    fp = plot.floor_profile(sample, d)
    xf, f = granrs.floor_forces(sample)
    xd, y = fp.lines[0].get_data()
    unit = sample.mass[~sample.fixed].mean() * sample.gravity / d
    want = granrs.floor_stress_from_forces(xf, f[:, 1], sample.width, np.asarray(xd) * d, d) / unit
    assert np.allclose(y, want, rtol=1e-12)
    # loaded state with its reference: the same as the response's own profile (on the same
    # x: the response centres on the requested load position, the difference of two states
    # on the loaded disk's centre)
    a = plot.floor_profile(response.sim, d, reference=sample, centered=False)
    b = plot.floor_profile(response, d, centered=False)
    assert np.allclose(a.sigma, b.sigma, rtol=1e-12, atol=1e-12)
    c = plot.floor_profile(response.sim, d, reference=sample)
    x_disk = response.sim.positions[response.meta["disk"], 0]
    at = np.mod(c.x * d + x_disk, sample.width)
    want = granrs.floor_stress_from_forces(response.x_floor, response.dfz, sample.width, at, d) / (7.0 / sample.width)
    assert np.allclose(c.sigma[0], want, rtol=1e-12, atol=1e-12)


def test_show_and_the_command_line(sample, tmp_path):
    from granrs.cli import main

    npz = tmp_path / "sample.npz"
    sample.save(npz)
    fig = plot.show(sample)
    # force chains, the stress map, the floor profile, the map's colour bar
    assert len(fig.axes) == 4
    assert fig.axes[3].get_ylabel().startswith(r"$\sigma_{zz}")
    out = tmp_path / "show.png"
    assert main(["show", str(npz), "--out", str(out), "--w", "2"]) == 0
    img = matplotlib.image.imread(out)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    # the picture is not blank: it has dark (chains) and coloured (map) pixels
    assert img[..., :3].min() < 0.2 and np.ptp(img[..., :3], axis=2).max() > 0.3
    with pytest.raises(SystemExit) as e:
        main(["show", str(tmp_path / "missing.npz"), "--out", str(out)])
    assert e.value.code == 2


def test_show_of_a_response_from_the_command_line(sample, response, tmp_path):
    from granrs.cli import main

    a, b = tmp_path / "sample.npz", tmp_path / "loaded.npz"
    sample.save(a)
    response.sim.save(b)
    fig = plot.show(response.sim, reference=sample, w=2 * sample.mean_diameter)
    # the map is the response's field (loaded minus unloaded), as stress_map draws it
    mesh = fig.axes[1].collections[0]
    want = plot.stress_map(response.sim, 2 * sample.mean_diameter, reference=sample)
    assert np.array_equal(np.asarray(mesh.get_array()), np.asarray(want.mesh.get_array()))
    # and the floor panel is the floor response over the box
    xd, y = fig.axes[2].lines[0].get_data()
    ref = granrs.floor_stress_from_forces(response.x_floor, response.dfz, sample.width, np.asarray(xd) * sample.mean_diameter,
                                          2 * sample.mean_diameter) / (7.0 / sample.width)
    assert np.allclose(y, ref, rtol=1e-12, atol=1e-12)
    out = tmp_path / "response.png"
    assert main(["show", str(b), "--reference", str(a), "--out", str(out)]) == 0 and out.stat().st_size > 0
    # a reference that is not the same sample is a one-line error, exit status 2
    other = granrs.prepare_sample(seed=3, n_bulk=100, n_floor=10, progress=False)
    other.save(tmp_path / "other.npz")
    with pytest.raises(SystemExit) as e:
        main(["show", str(b), "--reference", str(tmp_path / "other.npz"), "--out", str(out)])
    assert e.value.code == 2
