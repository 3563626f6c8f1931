// ICsiController over the station's CSI port (docs/csi-protocol.md): one blocking TCP
// connection per controller, one JSON line per request, one reply per request in order.
//
// Why blocking and thread-free: ECMtsCsi calls the controller from OpenSees' analysis loop and
// waits for every answer anyway; a waited ramp's reply is deferred by the station until the
// ramp is complete, so runRamp simply reads until that reply arrives.  Every read has a
// deadline (the reply timeout plus the ramp's own time), so a station that stops answering is
// an ICsiException, never a hang; a station that goes away closes the socket, which is one too.
#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <limits>
#include <map>

#include "impl.h"

namespace mtscsi {

namespace {

const char* const kProtocol = "vcontroller-csi";
const int kVersion = 1;
const char* const kEnvAddress = "VCONTROLLER_CSI";
const char* const kEnvTimeout = "VCONTROLLER_CSI_TIMEOUT";
const char* const kDefaultHost = "127.0.0.1";
const int kDefaultPort = 8090;  // the port of `vcontroller run` station files (stations/*.toml)
const size_t kMaxLine = 1u << 20;  // the protocol's line limit, LF included
const size_t kFeedbackCache = 64;  // completed ramps whose feedback is kept client-side

using Clock = std::chrono::steady_clock;

// "host:port", "[v6]:port"; the host may be empty (then the default host).
bool splitAddress(const std::string& text, std::string& host, int& port) {
    size_t colon = text.rfind(':');
    if (colon == std::string::npos) return false;
    std::string h = text.substr(0, colon), p = text.substr(colon + 1);
    if (p.empty() || p.size() > 5 || p.find_first_not_of("0123456789") != std::string::npos) return false;
    int n = std::atoi(p.c_str());
    if (n <= 0 || n >= 65536) return false;
    if (h.size() >= 2 && h.front() == '[' && h.back() == ']') h = h.substr(1, h.size() - 2);
    host = h.empty() ? kDefaultHost : h;
    port = n;
    return true;
}

std::string trim(const std::string& s) {
    size_t a = s.find_first_not_of(" \t\r\n");
    if (a == std::string::npos) return "";
    size_t b = s.find_last_not_of(" \t\r\n");
    return s.substr(a, b - a + 1);
}

// One TCP connection speaking the line protocol.
class Link {
public:
    Link(const std::string& host, int port, double timeout) : where_(host + ":" + std::to_string(port)) {
        addrinfo hints{};
        hints.ai_family = AF_UNSPEC;
        hints.ai_socktype = SOCK_STREAM;
        addrinfo* res = nullptr;
        int rc = getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &res);
        if (rc != 0) fail("cannot connect to the CSI port at " + where_ + ": " + gai_strerror(rc));
        std::string why = "no address";
        for (addrinfo* ai = res; ai != nullptr && fd_ < 0; ai = ai->ai_next) {
            int fd = ::socket(ai->ai_family, ai->ai_socktype | SOCK_CLOEXEC, ai->ai_protocol);
            if (fd < 0) { why = std::strerror(errno); continue; }
            if (connectWithin(fd, ai->ai_addr, ai->ai_addrlen, timeout, why)) fd_ = fd;
            else ::close(fd);
        }
        freeaddrinfo(res);
        if (fd_ < 0) fail("cannot connect to the CSI port at " + where_ + ": " + why);
        int one = 1;
        // requests are small and each waits for its reply: no Nagle, and ACK at once
        setsockopt(fd_, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
        quickack();
    }
    ~Link() { if (fd_ >= 0) ::close(fd_); }
    Link(const Link&) = delete;
    Link& operator=(const Link&) = delete;

    const std::string& where() const { return where_; }

    // Send one request line and read up to its reply; events met on the way go to `events`.
    Json call(long long id, const std::string& line, const std::string& op, double timeout,
              std::vector<Json>& events) {
        sendAll(line);
        auto deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(timeout));
        while (true) {
            while (!inbox_.empty()) {
                Json msg = std::move(inbox_.front());
                inbox_.pop_front();
                if (msg.find("event")) { events.push_back(std::move(msg)); continue; }
                const Json* rid = msg.find("id");
                if (rid == nullptr || rid->kind() != Json::Int || rid->asInt() != id)
                    fail("reply " + (rid ? rid->dump() : std::string("without id")) + " from " + where_ +
                         " while waiting for " + std::to_string(id));
                return msg;
            }
            double left = std::chrono::duration<double>(deadline - Clock::now()).count();
            if (left <= 0.0 || !receive(left)) {
                char buf[64];
                std::snprintf(buf, sizeof buf, "%g", timeout);
                fail(op + ": no reply from " + where_ + " within " + buf + " s");
            }
        }
    }

    // Events that have arrived (or arrive within `timeout` s) with no request pending.
    void pendingEvents(double timeout, std::vector<Json>& events) {
        if (inbox_.empty() && receive(timeout))
            while (receive(0.0)) {}
        while (!inbox_.empty()) {
            Json msg = std::move(inbox_.front());
            inbox_.pop_front();
            if (!msg.find("event")) fail("unexpected reply from " + where_ + " with no request pending");
            events.push_back(std::move(msg));
        }
    }

private:
    std::string where_;
    int fd_ = -1;
    std::string buffer_;
    std::deque<Json> inbox_;

    static bool connectWithin(int fd, const sockaddr* addr, socklen_t len, double timeout, std::string& why) {
        int flags = fcntl(fd, F_GETFL, 0);
        fcntl(fd, F_SETFL, flags | O_NONBLOCK);
        int rc = ::connect(fd, addr, len);
        if (rc != 0 && errno != EINPROGRESS) { why = std::strerror(errno); return false; }
        if (rc != 0) {
            pollfd p{fd, POLLOUT, 0};
            int n;
            do n = ::poll(&p, 1, static_cast<int>(timeout * 1000.0)); while (n < 0 && errno == EINTR);
            if (n == 0) { why = "timed out"; return false; }
            int err = 0;
            socklen_t el = sizeof err;
            getsockopt(fd, SOL_SOCKET, SO_ERROR, &err, &el);
            if (n < 0 || err != 0) { why = std::strerror(n < 0 ? errno : err); return false; }
        }
        fcntl(fd, F_SETFL, flags);
        return true;
    }

    void quickack() {
#ifdef TCP_QUICKACK
        int one = 1;  // Linux clears it after each ACK it sends, so re-arm after every read
        setsockopt(fd_, IPPROTO_TCP, TCP_QUICKACK, &one, sizeof one);
#endif
    }

    void sendAll(const std::string& data) {
        size_t off = 0;
        while (off < data.size()) {
            ssize_t n = ::send(fd_, data.data() + off, data.size() - off, MSG_NOSIGNAL);
            if (n < 0) {
                if (errno == EINTR) continue;
                fail("cannot send to " + where_ + ": " + std::strerror(errno));
            }
            off += static_cast<size_t>(n);
        }
    }

    // Read what arrives within `timeout` s into whole messages; false when nothing did.
    bool receive(double timeout) {
        pollfd p{fd_, POLLIN, 0};
        int ms = timeout <= 0.0 ? 0 : static_cast<int>(std::min(timeout * 1000.0 + 1.0, 2.0e9));
        int n;
        do n = ::poll(&p, 1, ms); while (n < 0 && errno == EINTR);
        if (n < 0) fail("connection to " + where_ + " failed: " + std::strerror(errno));
        if (n == 0) return false;
        char chunk[65536];
        ssize_t got;
        do got = ::recv(fd_, chunk, sizeof chunk, 0); while (got < 0 && errno == EINTR);
        if (got < 0) fail("connection to " + where_ + " failed: " + std::strerror(errno));
        if (got == 0) fail("the station at " + where_ + " closed the CSI connection");
        quickack();
        buffer_.append(chunk, static_cast<size_t>(got));
        size_t start = 0;
        while (true) {
            size_t nl = buffer_.find('\n', start);
            if (nl == std::string::npos) break;
            if (nl + 1 - start > kMaxLine) fail("garbled reply from " + where_ + ": line longer than 1048576 bytes");
            std::string line = buffer_.substr(start, nl - start);
            start = nl + 1;
            if (!line.empty() && line.back() == '\r') line.pop_back();
            if (trim(line).empty()) continue;
            Json msg;
            try {
                msg = Json::parse(line);
            } catch (const std::exception& e) {
                fail("garbled reply from " + where_ + ": " + e.what());
            }
            if (msg.kind() != Json::Object) fail("garbled reply from " + where_ + ": not a JSON object");
            inbox_.push_back(std::move(msg));
        }
        buffer_.erase(0, start);
        if (buffer_.size() > kMaxLine) fail("garbled reply from " + where_ + ": line longer than 1048576 bytes");
        return true;
    }
};

// ------------------------------------------------------------------ station objects

class Station : public Mts::IMts793Station {
public:
    std::string name;
    const char* getName() const override { return name.c_str(); }
};

template <class I, class T>
class ReadList : public I {
public:
    std::vector<T> items;
    int count() const override { return static_cast<int>(items.size()); }
    const typename std::remove_reference<decltype(std::declval<const I&>()[0])>::type& operator[](int i) const override {
        if (i < 0 || i >= count())
            fail("index " + std::to_string(i) + " out of range for a list of " + std::to_string(count()));
        return items[static_cast<size_t>(i)];
    }
};

class ControlMode : public Mts::IMts793ControlMode {
public:
    std::string name, feedback;
    const char* getName() const override { return name.c_str(); }
    const char* getFeedbackSignal() const override { return feedback.c_str(); }
};

using ControlModeList = ReadList<Mts::IMts793ControlModeList, ControlMode>;

class ControlChannel : public Mts::IMts793ControlChannel {
public:
    std::string name;
    ControlModeList modes;
    const char* getName() const override { return name.c_str(); }
    const Mts::IMts793ControlModeList& getModes() const override { return modes; }
};

class Signal : public Mts::IMts793Signal {
public:
    std::string name, dimension;
    const char* getName() const override { return name.c_str(); }
    const char* getDimension() const override { return dimension.c_str(); }
};

class Unit : public Mts::IMts793Unit {
public:
    std::string name;
    const char* getName() const override { return name.c_str(); }
};

using UnitList = ReadList<Mts::IMts793UnitList, Unit>;

class Dimension : public Mts::IMts793Dimension {
public:
    std::string name;
    Unit defaultUnit;
    UnitList units;
    const char* getName() const override { return name.c_str(); }
    const Mts::IMts793Unit& getDefaultUnit() const override { return defaultUnit; }
    const Mts::IMts793UnitList& getUnits() const override { return units; }
};

using StationList = ReadList<Mts::IMts793StationList, Station>;
using ControlChannelList = ReadList<Mts::IMts793ControlChannelList, ControlChannel>;
using SignalList = ReadList<Mts::IMts793SignalList, Signal>;
using DimensionList = ReadList<Mts::IMts793DimensionList, Dimension>;

// Reply fields, with a CsiError naming what is missing or of the wrong type.
const Json& field(const Json& msg, const std::string& op, const char* key) {
    const Json* f = msg.find(key);
    if (f == nullptr) fail("the station's " + op + " reply lacks " + quoted(key));
    return *f;
}

std::string textField(const Json& msg, const std::string& op, const char* key) {
    const Json& f = field(msg, op, key);
    if (f.kind() != Json::String) fail("the station's " + op + " reply has a non-string " + quoted(key));
    return f.asString();
}

const std::vector<Json>& listField(const Json& msg, const std::string& op, const char* key) {
    const Json& f = field(msg, op, key);
    if (f.kind() != Json::Array) fail("the station's " + op + " reply has a non-list " + quoted(key));
    return f.items();
}

std::vector<double> feedbackValues(const Json& msg, const std::string& op) {
    std::vector<double> out;
    for (const Json& v : listField(msg, op, "values")) {
        if (v.isNull()) out.push_back(std::numeric_limits<double>::quiet_NaN());  // invalid signal
        else if (v.isNumber()) out.push_back(v.asDouble());
        else fail("the station's " + op + " reply has a non-number feedback value");
    }
    return out;
}

// ------------------------------------------------------------------ the controller

class Controller : public Mts::ICsiController {
public:
    Controller() {
        const char* t = std::getenv(kEnvTimeout);
        if (t != nullptr && *t != '\0') {
            char* end = nullptr;
            double v = std::strtod(t, &end);
            if (end != t && *end == '\0' && std::isfinite(v) && v > 0.0) timeout_ = v;
            else badTimeout_ = std::string(kEnvTimeout) + "=" + quoted(t) + " is not a positive number of seconds";
        }
    }
    ~Controller() override = default;

    const Mts::IMts793StationList& getStations() const override {
        Json r = call("getStations", Json::object());
        stations_.items.clear();
        for (const Json& s : listField(r, "getStations", "stations")) {
            Station st;
            st.name = s.kind() == Json::String ? s.asString() : s.dump();
            stations_.items.push_back(st);
        }
        return stations_;
    }

    const Mts::IMts793ControlChannelList& getControlChannels() const override {
        Json r = call("getControlChannels", Json::object());
        channels_.items.clear();
        for (const Json& c : listField(r, "getControlChannels", "channels")) {
            ControlChannel ch;
            ch.name = textField(c, "getControlChannels", "name");
            for (const Json& m : listField(c, "getControlChannels", "modes")) {
                ControlMode mode;
                mode.name = textField(m, "getControlChannels", "name");
                mode.feedback = textField(m, "getControlChannels", "feedbackSignal");
                ch.modes.items.push_back(mode);
            }
            channels_.items.push_back(ch);
        }
        return channels_;
    }

    const Mts::IMts793SignalList& getSignals() const override {
        Json r = call("getSignals", Json::object());
        signals_.items.clear();
        for (const Json& s : listField(r, "getSignals", "signals")) {
            Signal sig;
            sig.name = textField(s, "getSignals", "name");
            sig.dimension = textField(s, "getSignals", "dimension");
            signals_.items.push_back(sig);
        }
        return signals_;
    }

    const Mts::IMts793DimensionList& getDimensions() const override {
        Json r = call("getDimensions", Json::object());
        dimensions_.items.clear();
        for (const Json& d : listField(r, "getDimensions", "dimensions")) {
            Dimension dim;
            dim.name = textField(d, "getDimensions", "name");
            dim.defaultUnit.name = textField(d, "getDimensions", "defaultUnit");
            for (const Json& u : listField(d, "getDimensions", "units")) {
                Unit unit;
                unit.name = u.kind() == Json::String ? u.asString() : u.dump();
                dim.units.items.push_back(unit);
            }
            dimensions_.items.push_back(dim);
        }
        return dimensions_;
    }

    const char* getStationName() const override {
        if (stationName_.empty()) stationName_ = textField(call("getStationName", Json::object()), "getStationName", "name");
        return stationName_.c_str();
    }

    void setStationName(const char* name) override {
        if (name == nullptr) fail("station name must be a string, not a null pointer");
        Json p = Json::object();
        p.set("name", Json::string(name));
        call("setStationName", p);
        stationName_ = name;
    }

    Mts::ICsiConfiguration& getConfiguration() override { return config_; }

    void loadConfiguration(const char* cfgFile) override {
        if (cfgFile == nullptr) fail("loadConfiguration needs a file name, not a null pointer");
        Configuration fresh;
        fresh.load(cfgFile);
        fresh.check();
        if (!link_) pendingAddress_ = fresh.address;  // the file may name the station
        Json p = Json::object();
        p.set("configuration", fresh.toJson());
        call("loadConfiguration", p);
        config_.copyFrom(fresh);
        cache_.clear();
    }

    void saveConfiguration(const char* cfgFile) override {
        if (cfgFile == nullptr) fail("saveConfiguration needs a file name, not a null pointer");
        config_.save(cfgFile);
    }

    void reset() override {
        if (link_) call("reset", Json::object());
        config_.clear();
        config_.fileName.clear();
        forget();
    }

    void startHardware() override { call("startHardware", Json::object(), timeout_ * 2.0); }
    void startTest() override { call("startTest", Json::object()); }
    void stopTest() override { call("stopTest", Json::object()); }
    void stopHardware() override { call("stopHardware", Json::object()); }
    void resetTime() override { call("resetTime", Json::object()); }

    Mts::CsiControllerState getState() const override {
        if (link_) call("getState", Json::object());
        return state_;
    }

    Mts::ICsiCtlrEvents* getEventHandler() override { return handler_; }
    void setEventHandler(Mts::ICsiCtlrEvents* evts) override { handler_ = evts; }

    int runRamp(Mts::ICsiRamp* ramp) override {
        if (ramp == nullptr) fail("runRamp needs a ramp, not a null pointer");
        int ndof = dofCount();
        int n = ramp->getChannelCount();
        if (n != ndof)
            fail("ramp has " + std::to_string(n) + " channels but the configuration has " + std::to_string(ndof) +
                 " degrees of freedom");
        double t = ramp->getRampTime();
        if (!std::isfinite(t) || t < 0.0) fail("rampTime must be a finite number >= 0 (got " + pythonFloatRepr(t) + ")");
        Json values = Json::array();
        for (int i = 0; i < n; ++i) {
            double v = (*ramp)[i];
            if (!std::isfinite(v)) fail("ramp value " + std::to_string(i) + " must be finite (got " + pythonFloatRepr(v) + ")");
            values.push(Json::number(v));
        }
        bool wait = ramp->getWaitUntilCompletion();
        Json p = Json::object();
        p.set("rampTime", Json::number(t));
        p.set("values", std::move(values));
        p.set("wait", Json::boolean(wait));
        Json r = call("runRamp", p, timeout_ + (wait ? t : 0.0));
        int id = idField(r, "runRamp", "rampId");
        durations_[id] = t;
        completed(r, "runRamp", id, false);
        return id;
    }

    int runProfile(Mts::ICsiProfile* profile) override {
        if (profile == nullptr) fail("runProfile needs a profile, not a null pointer");
        int ndof = dofCount();
        int n = profile->getChannelCount();
        if (n != ndof)
            fail("profile has " + std::to_string(n) + " channels but the configuration has " + std::to_string(ndof) +
                 " degrees of freedom");
        int np = profile->getPointCount();
        if (np == 0) fail("profile has no points");
        Json points = Json::array();
        for (int k = 0; k < np; ++k) {
            Json row = Json::array();
            for (int c = 0; c < n; ++c) {
                double v = profile->point(c, k);
                if (!std::isfinite(v))
                    fail("profile point " + std::to_string(k) + " channel " + std::to_string(c) + " must be finite");
                row.push(Json::number(v));
            }
            points.push(std::move(row));
        }
        double dt = profile->getDeltaT();
        bool wait = profile->getWaitUntilCompletion();
        Json p = Json::object();
        p.set("deltaT", Json::number(dt));
        p.set("points", std::move(points));
        p.set("wait", Json::boolean(wait));
        double duration = dt * np;
        Json r = call("runProfile", p, timeout_ + (wait ? duration : 0.0));
        int id = idField(r, "runProfile", "profileId");
        durations_[id] = duration;
        completed(r, "runProfile", id, true);
        return id;
    }

    bool acquireFeedback(int rampId, double* vals) override {
        if (vals == nullptr) fail("acquireFeedback needs a buffer, not a null pointer");
        std::vector<double> values;
        auto hit = rampId != -1 ? cache_.find(rampId) : cache_.end();
        if (hit != cache_.end()) {
            values = hit->second;
        } else {
            Json p = Json::object();
            p.set("rampId", Json::integer(rampId));
            auto d = durations_.find(rampId);
            Json r = call("acquireFeedback", p, timeout_ + (d != durations_.end() ? d->second : 0.0));
            values = feedbackValues(r, "acquireFeedback");
            if (rampId != -1) remember(rampId, values);
        }
        for (size_t i = 0; i < values.size(); ++i) vals[i] = values[i];
        return true;
    }

private:
    mutable std::unique_ptr<Link> link_;
    mutable Mts::CsiControllerState state_ = Mts::CsiCtlrInitial;
    mutable std::string stationName_;
    mutable StationList stations_;
    mutable ControlChannelList channels_;
    mutable SignalList signals_;
    mutable DimensionList dimensions_;
    mutable long long nextId_ = 1;
    mutable Configuration config_;
    std::string pendingAddress_;
    std::string badTimeout_;
    double timeout_ = 30.0;
    Mts::ICsiCtlrEvents* handler_ = nullptr;
    mutable std::map<int, std::vector<double>> cache_;
    mutable std::deque<int> cacheOrder_;
    mutable std::map<int, double> durations_;

    int dofCount() const {
        int n = config_.dofCount();
        if (n == 0) fail("no configuration is loaded");
        return n;
    }

    static int idField(const Json& r, const std::string& op, const char* key) {
        const Json& f = field(r, op, key);
        if (f.kind() != Json::Int) fail("the station's " + op + " reply has a non-integer " + quoted(key));
        return static_cast<int>(f.asInt());
    }

    void remember(int id, const std::vector<double>& values) const {
        if (cache_.find(id) == cache_.end()) cacheOrder_.push_back(id);
        cache_[id] = values;
        while (cache_.size() > kFeedbackCache && !cacheOrder_.empty()) {
            cache_.erase(cacheOrder_.front());
            cacheOrder_.pop_front();
        }
    }

    void completed(const Json& r, const std::string& op, int id, bool profile) {
        const Json* done = r.find("done");
        if (done == nullptr || done->kind() != Json::Bool || !done->asBool()) return;
        std::vector<double> values = feedbackValues(r, op);
        remember(id, values);
        if (handler_) {
            if (profile) handler_->profileComplete(this, id, values.data());
            else handler_->rampComplete(this, id, values.data());
        }
    }

    void forget() const {
        state_ = Mts::CsiCtlrInitial;
        cache_.clear();
        cacheOrder_.clear();
        durations_.clear();
    }

    void resolve(std::string& host, int& port) const {
        if (!badTimeout_.empty()) fail(badTimeout_);
        const char* env = std::getenv(kEnvAddress);
        std::string e = env ? trim(env) : "";
        if (!e.empty()) {
            if (!splitAddress(e, host, port)) fail(std::string(kEnvAddress) + "=" + quoted(e) + " is not host:port");
            return;
        }
        std::string a = trim(pendingAddress_);
        if (!a.empty()) {
            if (!splitAddress(a, host, port))
                fail("the configuration's vcontrollerAddress " + quoted(a) + " is not host:port");
            return;
        }
        host = kDefaultHost;
        port = kDefaultPort;
    }

    void connect() const {
        std::string host;
        int port = 0;
        resolve(host, port);
        link_ = std::make_unique<Link>(host, port, timeout_);
        Json p = Json::object();
        p.set("protocol", Json::string(kProtocol));
        p.set("version", Json::integer(kVersion));
        p.set("client", Json::string("libMtsCsiCom"));
        p.set("events", Json::boolean(true));
        std::string where = link_->where();
        Json r;
        try {
            r = call("hello", p);
        } catch (const CsiError& e) {
            // a port of another protocol (genericClient's binary frames) closes or never answers
            link_.reset();
            fail(std::string(e.what()) + " (is " + where +
                 " the station's CSI port? vcontroller run STATION --protocol csi)");
        }
        if (const Json* st = r.find("station"); st && st->kind() == Json::String) stationName_ = st->asString();
    }

    Json call(const std::string& op, const Json& params, double timeout = -1.0) const {
        if (!link_) connect();
        Json req = Json::object();
        long long id = nextId_;
        req.set("id", Json::integer(id));
        req.set("op", Json::string(op));
        for (const auto& m : params.members()) req.set(m.first, m.second);
        std::string line = req.dump() + "\n";
        if (line.size() > kMaxLine)
            fail(op + ": the request would be " + std::to_string(line.size()) +
                 " bytes, more than the CSI protocol's 1048576-byte line limit; nothing was sent");
        ++nextId_;
        std::vector<Json> events;
        Json reply;
        try {
            reply = link_->call(id, line, op, timeout < 0.0 ? timeout_ : timeout, events);
        } catch (const CsiError&) {
            // a lost link is a forgotten controller on the station too: start again from Initial
            link_.reset();
            forget();
            config_.clear();
            throw;
        }
        if (const Json* s = reply.find("state"); s && s->kind() == Json::String) state_ = parseState(s->asString());
        dispatch(events);
        const Json* ok = reply.find("ok");
        if (ok == nullptr || ok->kind() != Json::Bool) fail("the station's " + op + " reply lacks 'ok'");
        if (!ok->asBool()) {
            const Json* err = reply.find("error");
            fail(err && err->kind() == Json::String ? err->asString() : op + " was refused");
        }
        return reply;
    }

    static Mts::CsiControllerState parseState(const std::string& s) {
        if (s == "Initial") return Mts::CsiCtlrInitial;
        if (s == "Ready") return Mts::CsiCtlrReady;
        if (s == "HardwareReady") return Mts::CsiCtlrHardwareReady;
        if (s == "TestRunning") return Mts::CsiCtlrTestRunning;
        fail("station reported an unknown CSI state " + quoted(s));
    }

    void dispatch(const std::vector<Json>& events) const {
        auto* self = const_cast<Controller*>(this);
        for (const Json& ev : events) {
            if (const Json* s = ev.find("state"); s && s->kind() == Json::String) state_ = parseState(s->asString());
            const Json* name = ev.find("event");
            std::string kind = name && name->kind() == Json::String ? name->asString() : "";
            if (kind == "rampComplete" || kind == "profileComplete") {
                bool profile = kind == "profileComplete";
                const Json* idj = ev.find(profile ? "profileId" : "rampId");
                if (idj == nullptr || idj->kind() != Json::Int) continue;
                int id = static_cast<int>(idj->asInt());
                std::vector<double> values = feedbackValues(ev, kind);
                remember(id, values);
                if (handler_) {
                    if (profile) handler_->profileComplete(self, id, values.data());
                    else handler_->rampComplete(self, id, values.data());
                }
            } else if (kind == "error") {
                const Json* m = ev.find("message");
                if (handler_) handler_->error(m && m->kind() == Json::String ? m->asString().c_str() : "");
            }
        }
    }
};

}  // namespace

}  // namespace mtscsi

// ------------------------------------------------------------------ the interfaces' out-of-line parts

namespace Mts {

ICsiDegreeOfFreedom::~ICsiDegreeOfFreedom() = default;
ICsiDegreeOfFreedomList::~ICsiDegreeOfFreedomList() = default;
ICsiFeedbackSignal::~ICsiFeedbackSignal() = default;
ICsiFeedbackSignalList::~ICsiFeedbackSignalList() = default;
ICsiControlPoint::~ICsiControlPoint() = default;
ICsiControlPointList::~ICsiControlPointList() = default;
ICsiDimensionUnit::~ICsiDimensionUnit() = default;
ICsiDimensionUnitList::~ICsiDimensionUnitList() = default;
ICsiConfiguration::~ICsiConfiguration() = default;
ICsiException::~ICsiException() = default;
ICsiRamp::~ICsiRamp() = default;
ICsiProfile::~ICsiProfile() = default;
ICsiCtlrEvents::~ICsiCtlrEvents() = default;
void ICsiCtlrEvents::rampComplete(ICsiController*, int, double*) {}
void ICsiCtlrEvents::profileComplete(ICsiController*, int, double*) {}
void ICsiCtlrEvents::error(const char*) {}
IMts793Station::~IMts793Station() = default;
IMts793StationList::~IMts793StationList() = default;
IMts793ControlMode::~IMts793ControlMode() = default;
IMts793ControlModeList::~IMts793ControlModeList() = default;
IMts793ControlChannel::~IMts793ControlChannel() = default;
IMts793ControlChannelList::~IMts793ControlChannelList() = default;
IMts793Signal::~IMts793Signal() = default;
IMts793SignalList::~IMts793SignalList() = default;
IMts793Unit::~IMts793Unit() = default;
IMts793UnitList::~IMts793UnitList() = default;
IMts793Dimension::~IMts793Dimension() = default;
IMts793DimensionList::~IMts793DimensionList() = default;
ICsiController::~ICsiController() = default;

ICsiController* CsiFactory::newController() { return new mtscsi::Controller(); }
ICsiControlPoint* CsiFactory::newControlPoint() { return new mtscsi::ControlPoint(); }
ICsiConfiguration* CsiFactory::newConfiguration() { return new mtscsi::Configuration(); }
ICsiDegreeOfFreedom* CsiFactory::newDegreeOfFreedom() { return new mtscsi::DegreeOfFreedom(); }
ICsiDimensionUnit* CsiFactory::newDimensionUnit() { return new mtscsi::DimensionUnit(); }
ICsiFeedbackSignal* CsiFactory::newFeedbackSignal() { return new mtscsi::FeedbackSignal(); }
ICsiProfile* CsiFactory::newProfile() { return new mtscsi::Profile(); }
ICsiRamp* CsiFactory::newRamp() { return new mtscsi::Ramp(); }

}  // namespace Mts
