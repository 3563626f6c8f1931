// A test driver for libMtsCsiCom that calls the CSI the way OpenFresco's ECMtsCsi does:
// newController, loadConfiguration, the configuration's counts, startHardware + startTest,
// acquireFeedback(-1) for the initial values, then per step a waited ramp of the trial
// displacements (newRamp, setWaitUntilCompletion, setChannelCount, setRampTime, (*ramp)[i])
// and acquireFeedback(rampId) of displacements and forces; finally reset and delete.
//
//   driver run CFG [--steps N] [--ramp-time S] [--amplitude A] [--targets a,b,..]
//              [--wait-stdin] [--stop] [--events]
//   driver bench CFG [--steps N] [--ramp-time S]        one JSON line: steps, seconds, steps/s
//   driver dump CFG [--save OUT]                         the configuration as ICsiConfiguration sees it
//   driver profile CFG --csv FILE [--with-time] [--save OUT]
//              ICsiProfile::load of FILE (saved again as OUT and OUT.t, with the time column);
//              with VCONTROLLER_CSI set, also runProfile (waited) on the station and its feedback
//
// run prints "config DOFS FEEDBACK", "initial v..." and one "step k targets... | feedback..."
// line per step (%.17g, so the test reads the exact doubles), then "done".  With --events an
// ICsiCtlrEvents handler prints "event rampComplete ID v...", "event error MESSAGE" lines.  Any ICsiException
// ends it with "ICsiException: <what()>" on stderr and exit code 3.
#include <MtsCsi.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <string>
#include <vector>

namespace {

struct Options {
    std::string mode, cfg, save, csv;
    bool withTime = false;
    int steps = 20;
    double rampTime = 0.01;
    double amplitude = 1.0;
    std::vector<double> targets;
    bool waitStdin = false;
    bool stop = false;
    bool events = false;
};

class PrintEvents : public Mts::ICsiCtlrEvents {
public:
    explicit PrintEvents(int n) : n_(n) {}
    void rampComplete(Mts::ICsiController*, int rampId, double* vals) override {
        std::printf("event rampComplete %d", rampId);
        for (int i = 0; i < n_; ++i) std::printf(" %.17g", vals[i]);
        std::printf("\n");
    }
    void error(const char* msg) override { std::printf("event error %s\n", msg); }

private:
    int n_;
};

int usage() {
    std::fprintf(stderr, "usage: driver run|bench|dump CFG [options] (see driver.cpp)\n");
    return 2;
}

std::vector<double> parseList(const char* text) {
    std::vector<double> out;
    std::string s(text);
    size_t start = 0;
    while (start <= s.size()) {
        size_t comma = s.find(',', start);
        std::string cell = s.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
        out.push_back(std::strtod(cell.c_str(), nullptr));
        if (comma == std::string::npos) break;
        start = comma + 1;
    }
    return out;
}

// The trial displacement of DOF j at step k: a sine per DOF, or the given list (all DOFs).
double trial(const Options& o, int k, int j) {
    if (!o.targets.empty()) return o.targets[static_cast<size_t>(k) % o.targets.size()];
    return o.amplitude * std::sin(0.3 * (k + 1) + 0.7 * j) * (1.0 + 0.25 * j);
}

void printValues(const char* tag, const double* v, int n) {
    std::printf("%s", tag);
    for (int i = 0; i < n; ++i) std::printf(" %.17g", v[i]);
}

// ECMtsCsi::control(): a waited ramp of every control signal, rampId kept for acquire().
int control(Mts::ICsiController* ctl, const std::vector<double>& ctrl, double rampTime) {
    Mts::ICsiRamp* ramp = Mts::CsiFactory::newRamp();
    ramp->setWaitUntilCompletion(true);
    ramp->setChannelCount(static_cast<int>(ctrl.size()));
    ramp->setRampTime(rampTime);
    for (size_t i = 0; i < ctrl.size(); ++i) (*ramp)[static_cast<int>(i)] = ctrl[i];
    int id = 0;
    try {
        id = ctl->runRamp(ramp);
    } catch (...) {
        delete ramp;
        throw;
    }
    delete ramp;
    return id;
}

void counts(Mts::ICsiController* ctl, int& dofs, int& fdbk) {
    // ECMtsCsi::setSize(): the loaded configuration's control points, DOFs and feedback signals
    Mts::ICsiConfiguration& cfg = ctl->getConfiguration();
    dofs = 0;
    fdbk = 0;
    for (int i = 0; i < cfg.getControlPoints().count(); ++i) {
        Mts::ICsiControlPoint& cp = cfg.getControlPoints()[i];
        dofs += cp.getDegreesOfFreedom().count();
        fdbk += cp.getFeedbackSignals().count();
    }
}

int run(const Options& o, bool bench) {
    Mts::ICsiController* ctl = Mts::CsiFactory::newController();
    try {
        ctl->loadConfiguration(o.cfg.c_str());
        int ndof = 0, nfb = 0;
        counts(ctl, ndof, nfb);
        if (!bench) std::printf("config %d %d %s\n", ndof, nfb, ctl->getConfiguration().getFileName());
        std::vector<double> ctrl(static_cast<size_t>(ndof), 0.0), daq(static_cast<size_t>(nfb), 0.0);
        PrintEvents handler(nfb);
        if (o.events) ctl->setEventHandler(&handler);
        ctl->startHardware();
        ctl->startTest();
        int rampId = -1;  // ECMtsCsi: -1 reads the current feedback
        ctl->acquireFeedback(rampId, daq.data());
        if (!bench) {
            printValues("initial", daq.data(), nfb);
            std::printf("\n");
            std::fflush(stdout);
        }
        auto t0 = std::chrono::steady_clock::now();
        for (int k = 0; k < o.steps; ++k) {
            if (o.waitStdin) {
                std::string line;
                if (!std::getline(std::cin, line)) break;
            }
            for (int j = 0; j < ndof; ++j) ctrl[static_cast<size_t>(j)] = trial(o, k, j);
            rampId = control(ctl, ctrl, o.rampTime);
            ctl->acquireFeedback(rampId, daq.data());
            if (!bench) {
                std::printf("step %d", k);
                printValues("", ctrl.data(), ndof);
                printValues(" |", daq.data(), nfb);
                std::printf("\n");
                std::fflush(stdout);
            }
        }
        double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        if (o.stop) {
            ctl->stopTest();
            ctl->stopHardware();
        }
        ctl->reset();  // ~ECMtsCsi()
        delete ctl;
        if (bench)
            std::printf("{\"steps\": %d, \"seconds\": %.6f, \"steps_per_s\": %.3f}\n", o.steps, secs,
                        secs > 0 ? o.steps / secs : 0.0);
        else
            std::printf("done\n");
        return 0;
    } catch (const Mts::ICsiException& xcp) {
        std::fflush(stdout);
        std::fprintf(stderr, "ICsiException: %s\n", xcp.what());
        ctl->reset();  // as ECMtsCsi does after a failure (no station needed once the link is gone)
        delete ctl;
        return 3;
    }
}

int dump(const Options& o) {
    Mts::ICsiConfiguration* cfg = Mts::CsiFactory::newConfiguration();
    try {
        cfg->load(o.cfg.c_str());
        std::printf("configuration\t%s\t%s\n", cfg->getName(), cfg->getFileName());
        Mts::ICsiControlPointList& cps = cfg->getControlPoints();
        for (int i = 0; i < cps.count(); ++i) {
            std::printf("controlPoint\t%s\n", cps[i].getName());
            Mts::ICsiDegreeOfFreedomList& dofs = cps[i].getDegreesOfFreedom();
            for (int j = 0; j < dofs.count(); ++j)
                std::printf("dof\t%s\t%s\t%s\n", dofs[j].getName(), dofs[j].getMts793ControlChannel(),
                            dofs[j].getMts793ControlMode());
            Mts::ICsiFeedbackSignalList& fbs = cps[i].getFeedbackSignals();
            for (int j = 0; j < fbs.count(); ++j)
                std::printf("feedback\t%s\t%s\n", fbs[j].getName(), fbs[j].getMts793Signal());
        }
        Mts::ICsiDimensionUnitList& units = cfg->getDimensionUnits();
        for (int i = 0; i < units.count(); ++i)
            std::printf("unit\t%s\t%s\n", units[i].getDimension(), units[i].getUnit());
        if (units.count() > 0)  // by name, as the unit conversion looks it up
            std::printf("lookup\t%s\n", units[units[0].getDimension()].getUnit());
        if (!o.save.empty()) cfg->save(o.save.c_str());
        delete cfg;
        return 0;
    } catch (const Mts::ICsiException& xcp) {
        std::fprintf(stderr, "ICsiException: %s\n", xcp.what());
        delete cfg;
        return 3;
    }
}

int profile(const Options& o) {
    Mts::ICsiProfile* prof = Mts::CsiFactory::newProfile();
    Mts::ICsiController* ctl = nullptr;
    try {
        prof->load(o.withTime ? Mts::CsiProfileData_CSVwithTime : Mts::CsiProfileData_CSV, o.csv.c_str());
        std::printf("profile %d %d %.17g\n", prof->getPointCount(), prof->getChannelCount(), prof->getDeltaT());
        if (!o.save.empty()) {
            prof->save(Mts::CsiProfileData_CSV, o.save.c_str());
            prof->save(Mts::CsiProfileData_CSVwithTime, (o.save + ".t").c_str());
        }
        if (std::getenv("VCONTROLLER_CSI") != nullptr) {
            ctl = Mts::CsiFactory::newController();
            ctl->loadConfiguration(o.cfg.c_str());
            int ndof = 0, nfb = 0;
            counts(ctl, ndof, nfb);
            ctl->startHardware();
            ctl->startTest();
            prof->setWaitUntilCompletion(true);
            int id = ctl->runProfile(prof);
            std::vector<double> daq(static_cast<size_t>(nfb), 0.0);
            ctl->acquireFeedback(id, daq.data());
            std::printf("ran %d", id);
            printValues(" |", daq.data(), nfb);
            std::printf("\n");
            ctl->reset();
            delete ctl;
        }
        delete prof;
        return 0;
    } catch (const Mts::ICsiException& xcp) {
        std::fprintf(stderr, "ICsiException: %s\n", xcp.what());
        delete ctl;
        delete prof;
        return 3;
    }
}

}  // namespace

int main(int argc, char** argv) {
    if (argc < 3) return usage();
    Options o;
    o.mode = argv[1];
    o.cfg = argv[2];
    for (int i = 3; i < argc; ++i) {
        std::string a = argv[i];
        bool more = i + 1 < argc;
        if (a == "--steps" && more) o.steps = std::atoi(argv[++i]);
        else if (a == "--ramp-time" && more) o.rampTime = std::strtod(argv[++i], nullptr);
        else if (a == "--amplitude" && more) o.amplitude = std::strtod(argv[++i], nullptr);
        else if (a == "--targets" && more) o.targets = parseList(argv[++i]);
        else if (a == "--save" && more) o.save = argv[++i];
        else if (a == "--wait-stdin") o.waitStdin = true;
        else if (a == "--stop") o.stop = true;
        else if (a == "--events") o.events = true;
        else if (a == "--csv" && more) o.csv = argv[++i];
        else if (a == "--with-time") o.withTime = true;
        else return usage();
    }
    if (o.mode == "run") return run(o, false);
    if (o.mode == "bench") return run(o, true);
    if (o.mode == "dump") return dump(o);
    if (o.mode == "profile") return profile(o);
    return usage();
}
