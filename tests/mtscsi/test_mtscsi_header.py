"""MtsCsi.h as a consumer sees it: it compiles on its own in older C++ dialects with every
warning an error (OpenFresco's Makefile.def sets no -std), and a program that makes every
factory object, uses each list and deletes everything through the interfaces links against
libMtsCsiCom and runs (the out-of-line destructors and the events' default bodies are in
the library)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from mtscsi_helpers import BUILD_TIMEOUT, Build

PROGRAM = r"""
#include <MtsCsi.h>
#include <cstdio>
#include <cstring>

struct OnlyErrors : Mts::ICsiCtlrEvents {  // the other callbacks keep the library's bodies
    void error(const char*) {}
};

int main() {
    Mts::ICsiConfiguration* cfg = Mts::CsiFactory::newConfiguration();
    Mts::ICsiControlPoint* cp = Mts::CsiFactory::newControlPoint();
    cp->setName("CP");
    Mts::ICsiDegreeOfFreedom* dof = Mts::CsiFactory::newDegreeOfFreedom();
    dof->setName("DOF");
    dof->setMts793ControlChannel("Ch 1");
    dof->setMts793ControlMode("Displacement");
    cp->getDegreesOfFreedom().add(dof);
    Mts::ICsiFeedbackSignal* fb = Mts::CsiFactory::newFeedbackSignal();
    fb->setName("F"); fb->setMts793Signal("Ch 1 Force");
    cp->getFeedbackSignals().add(fb);
    cfg->getControlPoints().add(cp);
    Mts::ICsiDimensionUnit* du = Mts::CsiFactory::newDimensionUnit();
    du->setDimension("Volts"); du->setUnit("V");
    cfg->getDimensionUnits().add(du);
    int bad = 0;
    Mts::ICsiDimensionUnit* again = Mts::CsiFactory::newDimensionUnit();
    again->setDimension("Voltage");
    again->setUnit("mV");
    try {
        cfg->getDimensionUnits().add(again);  // the same dimension: refused, not taken over
    } catch (const Mts::ICsiException& e) {
        bad = std::strstr(e.what(), "already has dimension") != 0;
    }
    delete again;
    Mts::ICsiRamp* ramp = Mts::CsiFactory::newRamp();
    ramp->setChannelCount(2);
    (*ramp)[1] = 2.5;
    Mts::ICsiProfile* prof = Mts::CsiFactory::newProfile();
    prof->setChannelCount(1); prof->setPointCount(3); prof->point(0, 2) = 1.0;
    OnlyErrors events;
    Mts::ICsiCtlrEvents* base = &events;
    double v[1] = {0.0};
    base->rampComplete(0, 1, v);
    Mts::ICsiController* ctl = Mts::CsiFactory::newController();  // connects only when used
    ctl->setEventHandler(&events);
    std::printf("%d %d %s %g %d %d %s\n", cfg->getControlPoints().count(),
                cfg->getControlPoints()[0].getDegreesOfFreedom().count(),
                cfg->getDimensionUnits()["volts"].getUnit(), (*ramp)[1], prof->getPointCount(),
                bad, ctl->getEventHandler() == &events ? "handler" : "none");
    delete ctl; delete prof; delete ramp; delete cfg;
    return 0;
}
"""


@pytest.mark.parametrize("std", ["c++11", "c++14", "c++17"])
def test_header_compiles_alone_without_warnings(built: Build, std: str, tmp_path: Path) -> None:
    src = tmp_path / "only_header.cpp"
    src.write_text("#include <MtsCsi.h>\nint main() { return Mts::CsiCtlrInitial; }\n")
    proc = subprocess.run(["g++", f"-std={std}", "-Wall", "-Wextra", "-pedantic", "-Werror",
                           "-fsyntax-only", "-I", str(built.header.parent), str(src)],
                          capture_output=True, text=True, timeout=BUILD_TIMEOUT)
    assert proc.returncode == 0, proc.stderr


def test_a_consumer_links_and_owns_what_the_factory_makes(built: Build, tmp_path: Path) -> None:
    src = tmp_path / "consumer.cpp"
    src.write_text(PROGRAM)
    exe = tmp_path / "consumer"
    proc = subprocess.run(["g++", "-std=c++11", "-Wall", "-Wextra", "-Werror",
                           "-I", str(built.header.parent), str(src), "-L", str(built.lib.parent),
                           "-lMtsCsiCom", f"-Wl,-rpath,{built.lib.parent}", "-o", str(exe)],
                          capture_output=True, text=True, timeout=BUILD_TIMEOUT)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "1 1 V 2.5 3 1 handler"
