"""The round trip of docs/identification.md ("The round trip"): characterize
stations/uniaxial.toml, identify its command -> displacement loop, write the identified-plant
station with `--into`, and hold it to the original on a command neither saw.

The unseen command is El Centro-shaped: the relative displacement of a 2 Hz, 5 % damped
oscillator under examples/data/elcentro-1940-ns.csv (what a hybrid model of such a structure
sends its actuator), scaled to 10 mm peak.  The original's equivalent delay comes from its
own sine dwells (the station's cyclic command at 0.25, 0.5 and 1 Hz, fitted here by least
squares), not from the identify code.
"""

from __future__ import annotations

import json
import shlex
import shutil
from pathlib import Path

import numpy as np
from ident_helpers import ROOT, evaluate, vcontroller

RATE = 1024
START = 1.5  # s: the hydraulics are high from 1 s; the profile starts after them
DWELLS = (0.25, 0.5, 1.0)  # Hz: low against the loop's ~20 Hz bandwidth


def workdir(tmp_path: Path) -> Path:
    shutil.copytree(ROOT / "calcs", tmp_path / "calcs")
    (tmp_path / "stations").mkdir()
    shutil.copy(ROOT / "stations" / "uniaxial.toml", tmp_path / "stations")
    return tmp_path


def elcentro_command() -> tuple[np.ndarray, np.ndarray]:
    from scipy import signal

    data = np.loadtxt(ROOT / "examples" / "data" / "elcentro-1940-ns.csv", delimiter=",",
                      comments="#")
    t = np.arange(0.0, data[-1, 0], 1.0 / RATE)
    ag = np.interp(t, data[:, 0], data[:, 1])
    wn, zeta = 2 * np.pi * 2.0, 0.05
    _, x, _ = signal.lsim(signal.lti([-1.0], [1.0, 2 * zeta * wn, wn**2]), ag, t)
    return START + t, 10.0 * x / np.max(np.abs(x))


def with_profile(station: Path, csv: str) -> Path:
    """A copy of the station whose channel plays the profile instead of its cyclic sine."""
    text = station.read_text()
    cyclic = text[text.index('  type = "cyclic"'):text.index("  cycles = 0")]
    assert text.count(cyclic) == 1
    dest = station.with_name(station.stem + ".elcentro.toml")
    dest.write_text(text.replace(cyclic, f'  type = "profile"\n  file = "{csv}"\n')
                    .replace("  cycles = 0", "", 1))
    return dest


def record(station: Path, dest: Path, duration: float, *extra: str) -> dict[str, np.ndarray]:
    import h5py

    p = vcontroller("run", str(station), "--clock", "fast", "--duration", f"{duration:g}",
                    "--record", str(dest), "--quiet", "--no-ports", *extra)
    assert p.returncode == 0, p.stdout + p.stderr
    with h5py.File(dest) as h:
        return {k: np.asarray(h[k]) for k in ("time", "Ch 1 Command", "Ch 1 Displacement",
                                              "Interlock", "Hold")}


def slope_delay(f: np.ndarray, H: np.ndarray) -> float:
    """Equivalent delay: the least-squares slope through the origin of −∠H against ω."""
    w, phase = 2 * np.pi * f, -np.unwrap(np.angle(H))
    return float(np.sum(w * phase) / np.sum(w * w))


def dwell_ratio(rec: dict[str, np.ndarray], f: float, cycles: float) -> complex:
    """Output over input of the least-squares sinusoids over the last whole cycles."""
    t = rec["time"]
    m = t >= t[-1] - cycles / f
    A = np.column_stack([np.sin(2 * np.pi * f * t[m]), np.cos(2 * np.pi * f * t[m]),
                         np.ones(m.sum())])
    cu = np.linalg.lstsq(A, rec["Ch 1 Command"][m], rcond=None)[0]
    cy = np.linalg.lstsq(A, rec["Ch 1 Displacement"][m], rcond=None)[0]
    return complex(cy[0], cy[1]) / complex(cu[0], cu[1])


def test_round_trip_of_the_uniaxial_station(tmp_path: Path) -> None:
    cwd = workdir(tmp_path)
    station = cwd / "stations" / "uniaxial.toml"
    p = vcontroller("characterize", "stations/uniaxial.toml", "--channel", "Ch 1", "--test",
                    "noise", "--band", "0.5,40", "--amplitude", "2", "--duration", "8",
                    "--repeats", "4", "--seed", "3", "--record", "noise.h5", cwd=cwd)
    assert p.returncode == 0, p.stderr
    nxt = p.stdout.splitlines()[-1]
    assert nxt.startswith("next: vcontroller identify noise.h5 ") and "--into" in nxt, nxt
    words = shlex.split(nxt.removeprefix("next: "))
    p = vcontroller(*words[1:], "--json", "ident.json", cwd=cwd)
    assert p.returncode == 0, p.stdout + p.stderr
    identified = cwd / "stations" / "uniaxial.identified.toml"
    assert f"wrote {identified.relative_to(cwd)}" in p.stdout
    p = vcontroller("check", str(identified), cwd=cwd)
    assert p.returncode == 0, p.stdout + p.stderr
    doc = json.loads((cwd / "ident.json").read_text())

    # the unseen command, through both stations in displacement control
    t, x = elcentro_command()
    with open(cwd / "stations" / "elcentro.csv", "w") as fh:
        fh.write("time,value\n0,0\n")
        np.savetxt(fh, np.column_stack([t, x]), delimiter=",", fmt="%.9g")
    runs = [record(with_profile(s, "elcentro.csv"), cwd / f"{s.stem}.h5", t[-1] + 1.0)
            for s in (station, identified)]
    for rec in runs:
        assert not rec["Interlock"].any() and not rec["Hold"].any()
    orig, ident = (r["Ch 1 Displacement"] for r in runs)
    assert len(orig) == len(ident)
    i0 = int(START * RATE)
    y, e = orig[i0:], ident[i0:] - orig[i0:]
    assert np.max(np.abs(y)) > 9.0  # the command reached the displacement
    nrmse = np.sqrt(np.mean(e**2)) / np.sqrt(np.mean((y - y.mean())**2))
    print(f"round trip: NRMSE {nrmse:.4%}")
    assert nrmse < 0.02, nrmse

    # the original's equivalent delay from its own sine dwells, against the identified filter's
    f = np.array(DWELLS)
    H = np.array([dwell_ratio(record(station, cwd / "dwell.h5", 3.0 + 6.0 / fd,
                                     "--set", f"channels[0].command.frequency={fd}"),
                              fd, 4.0) for fd in f])
    assert np.all(np.abs(np.abs(H) - 1) < 0.02)  # P control of an integrator: DC gain 1
    original = slope_delay(f, H)
    # the loop's lag: 1/21 s for the shipped P (velocity constant about 21 1/s), less the
    # lead of its D, plus the valve's and filter's delays
    assert 0.015 < original < 0.040
    fitted = slope_delay(f, evaluate(doc, f))
    print(f"equivalent delay: original {original * 1e3:.3f} ms, identified {fitted * 1e3:.3f} ms")
    assert abs(fitted - original) < 0.5e-3, (fitted, original)
