// Configurations, ramps and profiles: the value objects of the CSI, no station needed.
//
// The .mtscs reader follows vcontroller/csi/config.py: every attribute of the format is
// required; a missing one, an unknown element, a second <...Set>, a DOCTYPE or malformed XML is
// an error naming the file and the line (a silently dropped DOF would move the wrong actuator);
// unknown attributes are ignored so files from newer tools still load.
#include <cctype>
#include <cerrno>
#include <cstring>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <system_error>

#include "impl.h"

namespace mtscsi {

void fail(const std::string& message) { throw CsiError(message); }

std::string quoted(const std::string& s) {
    // Python's repr of a plain string: single quotes unless the text has one and no double.
    bool single = s.find('\'') != std::string::npos;
    bool dbl = s.find('"') != std::string::npos;
    char q = (single && !dbl) ? '"' : '\'';
    std::string out(1, q);
    for (char c : s) {
        if (c == q || c == '\\') out += '\\';
        out += c;
    }
    out += q;
    return out;
}

static std::string need(const char* v, const char* what) {
    if (v == nullptr) fail(std::string(what) + " must be a string, not a null pointer");
    return std::string(v);
}

void DegreeOfFreedom::setName(const char* v) { name = need(v, "DegreeOfFreedom name"); }
void DegreeOfFreedom::setMts793ControlChannel(const char* v) { channel = need(v, "mts793ControlChannel"); }
void DegreeOfFreedom::setMts793ControlMode(const char* v) { mode = need(v, "mts793ControlMode"); }
void FeedbackSignal::setName(const char* v) { name = need(v, "FeedbackSignal name"); }
void FeedbackSignal::setMts793Signal(const char* v) { signal = need(v, "mts793Signal"); }
void ControlPoint::setName(const char* v) { name = need(v, "ControlPoint name"); }
void DimensionUnit::setDimension(const char* v) { dimension = need(v, "DimensionUnit dimension"); }
void DimensionUnit::setUnit(const char* v) { unit = need(v, "DimensionUnit unit"); }
void Configuration::setName(const char* v) { name = need(v, "Configuration name"); }
void Configuration::setFileName(const char* v) { fileName = need(v, "Configuration file name"); }

std::string dimensionKey(const std::string& dimension) {
    size_t a = dimension.find_first_not_of(" \t\r\n");
    size_t b = dimension.find_last_not_of(" \t\r\n");
    std::string key = a == std::string::npos ? "" : dimension.substr(a, b - a + 1);
    for (char& c : key) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    static const std::map<std::string, std::string> aliases = {
        {"volts", "voltage"},
        {"voltsrate", "voltagerate"},
        {"current", "electriccurrent"},
        {"resistance", "electricresistance"},
    };
    auto it = aliases.find(key);
    return it == aliases.end() ? key : it->second;
}

DimensionUnit* DimensionUnitList::findDimension(const std::string& dimension) const {
    std::string key = dimensionKey(dimension);
    for (const auto& du : list.all())
        if (dimensionKey(du->dimension) == key) return du.get();
    return nullptr;
}

void DimensionUnitList::add(Mts::ICsiDimensionUnit* du) {
    if (du != nullptr && findDimension(need(du->getDimension(), "DimensionUnit dimension")))
        fail("DimensionUnitSet already has dimension " + quoted(du->getDimension()));
    list.append(du, "dimension unit");
}

Mts::ICsiDimensionUnit& DimensionUnitList::operator[](const char* dimName) {
    DimensionUnit* du = findDimension(need(dimName, "dimension"));
    if (du == nullptr) fail("DimensionUnitSet has no dimension " + quoted(dimName));
    return *du;
}

// ------------------------------------------------------------------ configuration

void Configuration::clear() {
    name.clear();
    version = "1.0";
    address.clear();
    points.clear();
    units.clear();
}

void Configuration::copyFrom(const Configuration& o) {
    clear();
    name = o.name;
    version = o.version;
    fileName = o.fileName;
    address = o.address;
    for (const auto& cp : o.points.list.all()) {
        auto* n = new ControlPoint(cp->name);
        for (const auto& d : cp->dofs.list.all()) n->dofs.add(new DegreeOfFreedom(d->name, d->channel, d->mode));
        for (const auto& f : cp->feedback.list.all()) n->feedback.add(new FeedbackSignal(f->name, f->signal));
        points.add(n);
    }
    for (const auto& du : o.units.list.all()) units.add(new DimensionUnit(du->dimension, du->unit));
}

static bool blank(const std::string& s) { return s.find_first_not_of(" \t\r\n") == std::string::npos; }

void Configuration::check() const {
    std::string label = name.empty() ? "configuration" : "configuration " + quoted(name);
    if (points.count() == 0) fail(label + " has no control points");
    for (const auto& cp : points.list.all()) {
        if (cp->dofs.count() == 0) fail("control point " + quoted(cp->name) + " has no degrees of freedom");
        if (cp->feedback.count() == 0) fail("control point " + quoted(cp->name) + " has no feedback signals");
        for (const auto& d : cp->dofs.list.all()) {
            if (blank(d->channel)) fail("degree of freedom " + quoted(d->name) + " names no control channel");
            if (blank(d->mode)) fail("degree of freedom " + quoted(d->name) + " names no control mode");
        }
        for (const auto& f : cp->feedback.list.all())
            if (blank(f->signal)) fail("feedback signal " + quoted(f->name) + " names no 793 signal");
    }
}

int Configuration::dofCount() const {
    int n = 0;
    for (const auto& cp : points.list.all()) n += cp->dofs.count();
    return n;
}

int Configuration::feedbackCount() const {
    int n = 0;
    for (const auto& cp : points.list.all()) n += cp->feedback.count();
    return n;
}

Json Configuration::toJson() const {
    Json cfg = Json::object();
    cfg.set("name", Json::string(name));
    cfg.set("version", Json::string(version));
    Json cps = Json::array();
    for (const auto& cp : points.list.all()) {
        Json c = Json::object();
        c.set("name", Json::string(cp->name));
        Json dofs = Json::array();
        for (const auto& d : cp->dofs.list.all()) {
            Json o = Json::object();
            o.set("name", Json::string(d->name));
            o.set("mts793ControlChannel", Json::string(d->channel));
            o.set("mts793ControlMode", Json::string(d->mode));
            dofs.push(std::move(o));
        }
        c.set("degreesOfFreedom", std::move(dofs));
        Json fbs = Json::array();
        for (const auto& f : cp->feedback.list.all()) {
            Json o = Json::object();
            o.set("name", Json::string(f->name));
            o.set("mts793Signal", Json::string(f->signal));
            fbs.push(std::move(o));
        }
        c.set("feedbackSignals", std::move(fbs));
        cps.push(std::move(c));
    }
    cfg.set("controlPoints", std::move(cps));
    Json dus = Json::array();
    for (const auto& du : units.list.all()) {
        Json o = Json::object();
        o.set("dimension", Json::string(du->dimension));
        o.set("unit", Json::string(du->unit));
        dus.push(std::move(o));
    }
    cfg.set("dimensionUnits", std::move(dus));
    return cfg;
}

static std::string readFile(const std::string& path, const char* what) {
    std::ifstream in(path, std::ios::binary);
    if (!in) fail(std::string("cannot read ") + what + " " + quoted(path) + ": " + std::strerror(errno));
    std::ostringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

static void writeFileAtomically(const std::string& path, const std::string& text, const char* what) {
    std::string tmp = path + ".tmp";
    {
        std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
        if (!out) fail(std::string("cannot write ") + what + " " + quoted(path) + ": " + std::strerror(errno));
        out << text;
        out.flush();
        if (!out) {
            std::remove(tmp.c_str());
            fail(std::string("cannot write ") + what + " " + quoted(path));
        }
    }
    if (std::rename(tmp.c_str(), path.c_str()) != 0) {
        int err = errno;
        std::remove(tmp.c_str());
        fail(std::string("cannot write ") + what + " " + quoted(path) + ": " + std::strerror(err));
    }
}

void Configuration::load(const char* cfgName) {
    std::string path = cfgName ? std::string(cfgName) : fileName;
    if (path.empty()) fail("cannot load configuration: no file name given");
    std::string text = readFile(path, "configuration file");
    Configuration parsed;
    parseMtscs(text, path, parsed);
    copyFrom(parsed);
    fileName = path;
}

void Configuration::save(const char* cfgName) {
    std::string path = cfgName ? std::string(cfgName) : fileName;
    if (path.empty()) fail("cannot save configuration: no file name given");
    writeFileAtomically(path, toXml(), "configuration file");
    fileName = path;
}

// ------------------------------------------------------------------ XML writing (MTS's layout)

static std::string xmlAttr(const std::string& v) {
    std::string out;
    for (char c : v) {
        switch (c) {
            case '&': out += "&amp;"; break;
            case '<': out += "&lt;"; break;
            case '>': out += "&gt;"; break;
            case '\'': out += "&apos;"; break;
            case '"': out += "&quot;"; break;
            case '\t': out += "&#9;"; break;
            case '\n': out += "&#10;"; break;
            case '\r': out += "&#13;"; break;
            default:
                if (static_cast<unsigned char>(c) < 0x20) fail("a name contains a control character, which XML cannot hold");
                out += c;
        }
    }
    return out;
}

std::string Configuration::toXml() const {
    std::string o = "<?xml version='1.0' encoding='utf-8' ?>\n";
    o += "<Configuration name='" + xmlAttr(name) + "' version='" + xmlAttr(version) + "'>\n";
    if (points.count() == 0) {
        o += "  <ControlPointSet />\n";
    } else {
        o += "  <ControlPointSet>\n";
        for (const auto& cp : points.list.all()) {
            o += "    <ControlPoint name='" + xmlAttr(cp->name) + "'>\n";
            if (cp->dofs.count() == 0) {
                o += "      <DegreeOfFreedomSet />\n";
            } else {
                o += "      <DegreeOfFreedomSet>\n";
                for (const auto& d : cp->dofs.list.all())
                    o += "        <DegreeOfFreedom name='" + xmlAttr(d->name) + "' mts793ControlChannel='" +
                         xmlAttr(d->channel) + "' mts793ControlMode='" + xmlAttr(d->mode) + "' />\n";
                o += "      </DegreeOfFreedomSet>\n";
            }
            if (cp->feedback.count() == 0) {
                o += "      <FeedbackSignalSet />\n";
            } else {
                o += "      <FeedbackSignalSet>\n";
                for (const auto& f : cp->feedback.list.all())
                    o += "        <FeedbackSignal name='" + xmlAttr(f->name) + "' mts793Signal='" +
                         xmlAttr(f->signal) + "' />\n";
                o += "      </FeedbackSignalSet>\n";
            }
            o += "    </ControlPoint>\n";
        }
        o += "  </ControlPointSet>\n";
    }
    if (units.count() == 0) {
        o += "  <DimensionUnitSet />\n";
    } else {
        o += "  <DimensionUnitSet>\n";
        for (const auto& du : units.list.all())
            o += "    <DimensionUnit dimension='" + xmlAttr(du->dimension) + "' unit='" + xmlAttr(du->unit) + "' />\n";
        o += "  </DimensionUnitSet>\n";
    }
    o += "</Configuration>\n";
    return o;
}

// ------------------------------------------------------------------ XML reading

namespace {

struct XmlError {
    std::string message;
    int line;
};

struct Node {
    std::string tag;
    std::vector<std::pair<std::string, std::string>> attrs;
    int line = 0;
    std::vector<Node> children;
    const std::string* attr(const std::string& k) const {
        for (const auto& a : attrs)
            if (a.first == k) return &a.second;
        return nullptr;
    }
};

class XmlReader {
public:
    XmlReader(const std::string& text) : t_(text) {}

    Node document() {
        if (t_.compare(0, 3, "\xEF\xBB\xBF") == 0) p_ = 3;  // a UTF-8 byte-order mark
        misc(true);
        if (p_ >= t_.size() || t_[p_] != '<') error("no root element");
        Node root = element();
        misc(false);
        if (p_ < t_.size()) error("junk after document element");
        return root;
    }

private:
    const std::string& t_;
    size_t p_ = 0;
    int line_ = 1;
    int depth_ = 0;

    [[noreturn]] void error(const std::string& m) const { throw XmlError{"malformed XML: " + m, line_}; }

    void advance(size_t n) {
        for (size_t k = 0; k < n && p_ < t_.size(); ++k, ++p_)
            if (t_[p_] == '\n') ++line_;
    }
    bool at(const char* s) const { return t_.compare(p_, std::strlen(s), s) == 0; }
    void ws() {
        while (p_ < t_.size() && (t_[p_] == ' ' || t_[p_] == '\t' || t_[p_] == '\r' || t_[p_] == '\n')) advance(1);
    }
    void skipPast(const char* end, const char* what) {
        size_t e = t_.find(end, p_);
        if (e == std::string::npos) error(std::string("unclosed ") + what);
        advance(e + std::strlen(end) - p_);
    }

    // the prolog and what may follow the root: declarations, comments, PIs, white space
    void misc(bool prolog) {
        while (true) {
            ws();
            if (at("<?")) skipPast("?>", "processing instruction");
            else if (at("<!--")) skipPast("-->", "comment");
            else if (at("<!DOCTYPE") || at("<!ENTITY")) {
                if (prolog) throw XmlError{"DOCTYPE declarations are not allowed", line_};
                error("declaration after the document element");
            } else return;
        }
    }

    static bool nameChar(char c) {
        unsigned char u = static_cast<unsigned char>(c);
        return std::isalnum(u) || c == '_' || c == ':' || c == '-' || c == '.' || u >= 0x80;
    }
    std::string name() {
        size_t s = p_;
        if (p_ >= t_.size() || !(std::isalpha(static_cast<unsigned char>(t_[p_])) || t_[p_] == '_' || t_[p_] == ':' ||
                                static_cast<unsigned char>(t_[p_]) >= 0x80))
            error("not well-formed (invalid token)");
        while (p_ < t_.size() && nameChar(t_[p_])) ++p_;
        return t_.substr(s, p_ - s);
    }

    static void putUtf8(std::string& out, unsigned long cp) {
        if (cp < 0x80) out += static_cast<char>(cp);
        else if (cp < 0x800) { out += static_cast<char>(0xC0 | (cp >> 6)); out += static_cast<char>(0x80 | (cp & 0x3F)); }
        else if (cp < 0x10000) {
            out += static_cast<char>(0xE0 | (cp >> 12));
            out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
            out += static_cast<char>(0x80 | (cp & 0x3F));
        } else {
            out += static_cast<char>(0xF0 | (cp >> 18));
            out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
            out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
            out += static_cast<char>(0x80 | (cp & 0x3F));
        }
    }

    // an attribute value: references expanded, literal white space normalised to spaces
    std::string value() {
        char q = t_[p_];
        if (q != '\'' && q != '"') error("not well-formed (invalid token)");
        advance(1);
        std::string out;
        while (true) {
            if (p_ >= t_.size()) error("unclosed token");
            char c = t_[p_];
            if (c == q) { advance(1); break; }
            if (c == '<') error("not well-formed (invalid token)");
            if (c == '&') {
                size_t semi = t_.find(';', p_);
                if (semi == std::string::npos || semi - p_ > 12) error("not well-formed (invalid token)");
                std::string ref = t_.substr(p_ + 1, semi - p_ - 1);
                if (ref == "amp") out += '&';
                else if (ref == "lt") out += '<';
                else if (ref == "gt") out += '>';
                else if (ref == "apos") out += '\'';
                else if (ref == "quot") out += '"';
                else if (ref.size() > 1 && ref[0] == '#') {
                    unsigned long cp = 0;
                    const char* b = ref.data() + 1;
                    int base = 10;
                    if (ref[1] == 'x') { ++b; base = 16; }
                    auto r = std::from_chars(b, ref.data() + ref.size(), cp, base);
                    if (r.ec != std::errc() || r.ptr != ref.data() + ref.size() || cp == 0 || cp > 0x10FFFF ||
                        (cp < 0x20 && cp != 9 && cp != 10 && cp != 13) || (cp >= 0xD800 && cp < 0xE000))
                        error("reference to invalid character number");
                    putUtf8(out, cp);
                } else {
                    error("undefined entity");
                }
                advance(semi + 1 - p_);
                continue;
            }
            if (c == '\r') {
                out += ' ';
                advance(1);
                if (p_ < t_.size() && t_[p_] == '\n') advance(1);
                continue;
            }
            out += (c == '\t' || c == '\n') ? ' ' : c;
            advance(1);
        }
        return out;
    }

    Node element() {
        if (++depth_ > 64) error("elements nested too deeply");
        Node n;
        n.line = line_;
        advance(1);  // '<'
        n.tag = name();
        std::set<std::string> seen;
        while (true) {
            size_t before = p_;
            ws();
            if (p_ >= t_.size()) error("unclosed token");
            if (at("/>")) { advance(2); --depth_; return n; }
            if (t_[p_] == '>') { advance(1); break; }
            if (p_ == before) error("not well-formed (invalid token)");
            std::string key = name();
            ws();
            if (p_ >= t_.size() || t_[p_] != '=') error("not well-formed (invalid token)");
            advance(1);
            ws();
            if (p_ >= t_.size()) error("unclosed token");
            std::string v = value();
            if (!seen.insert(key).second) error("duplicate attribute");
            n.attrs.emplace_back(key, v);
        }
        // content: child elements; character data, comments, PIs and CDATA are ignored
        while (true) {
            if (p_ >= t_.size()) error("no element found");
            if (at("</")) {
                advance(2);
                std::string end = name();
                ws();
                if (end != n.tag || p_ >= t_.size() || t_[p_] != '>') error("mismatched tag");
                advance(1);
                --depth_;
                return n;
            }
            if (at("<!--")) skipPast("-->", "comment");
            else if (at("<![CDATA[")) skipPast("]]>", "CDATA section");
            else if (at("<?")) skipPast("?>", "processing instruction");
            else if (at("<!")) error("not well-formed (invalid token)");
            else if (t_[p_] == '<') n.children.push_back(element());
            else advance(1);
        }
    }
};

const std::map<std::string, std::vector<std::string>>& required() {
    static const std::map<std::string, std::vector<std::string>> r = {
        {"Configuration", {"name", "version"}},
        {"ControlPoint", {"name"}},
        {"DegreeOfFreedom", {"name", "mts793ControlChannel", "mts793ControlMode"}},
        {"FeedbackSignal", {"name", "mts793Signal"}},
        {"DimensionUnit", {"dimension", "unit"}},
    };
    return r;
}

const std::map<std::string, std::vector<std::string>>& children() {
    static const std::map<std::string, std::vector<std::string>> c = {
        {"Configuration", {"ControlPointSet", "DimensionUnitSet"}},
        {"ControlPointSet", {"ControlPoint"}},
        {"ControlPoint", {"DegreeOfFreedomSet", "FeedbackSignalSet"}},
        {"DegreeOfFreedomSet", {"DegreeOfFreedom"}},
        {"FeedbackSignalSet", {"FeedbackSignal"}},
        {"DimensionUnitSet", {"DimensionUnit"}},
        {"DegreeOfFreedom", {}},
        {"FeedbackSignal", {}},
        {"DimensionUnit", {}},
    };
    return c;
}

bool isSet(const std::string& tag) {
    return tag == "ControlPointSet" || tag == "DimensionUnitSet" || tag == "DegreeOfFreedomSet" ||
           tag == "FeedbackSignalSet";
}

void checkNode(const Node& n) {
    auto req = required().find(n.tag);
    if (req != required().end())
        for (const auto& a : req->second)
            if (!n.attr(a)) throw XmlError{"<" + n.tag + "> is missing attribute " + quoted(a), n.line};
    const auto& allowed = children().at(n.tag);
    std::set<std::string> seen;
    for (const auto& c : n.children) {
        bool ok = false;
        for (const auto& a : allowed) ok = ok || a == c.tag;
        if (!ok) {
            std::string expect;
            for (const auto& a : allowed) expect += (expect.empty() ? "" : ", ") + ("<" + a + ">");
            throw XmlError{"unexpected element <" + c.tag + "> inside <" + n.tag + "> (expected " +
                               (expect.empty() ? "nothing" : expect) + ")",
                           c.line};
        }
        if (isSet(c.tag) && !seen.insert(c.tag).second)
            throw XmlError{"<" + n.tag + "> has more than one <" + c.tag + ">", c.line};
    }
}

std::vector<const Node*> kids(const Node& n, const std::string& setTag) {
    std::vector<const Node*> out;
    for (const auto& c : n.children)
        if (c.tag == setTag) {
            checkNode(c);
            for (const auto& k : c.children) out.push_back(&k);
        }
    return out;
}

}  // namespace

void parseMtscs(const std::string& text, const std::string& label, Configuration& cfg) {
    std::string where = label.empty() ? "<mtscs>" : label;
    try {
        Node root = XmlReader(text).document();
        if (root.tag != "Configuration")
            throw XmlError{"root element is <" + root.tag + ">, expected <Configuration>", root.line};
        checkNode(root);
        cfg.clear();
        cfg.name = *root.attr("name");
        cfg.version = *root.attr("version");
        if (const std::string* addr = root.attr("vcontrollerAddress")) cfg.address = *addr;
        for (const Node* cpn : kids(root, "ControlPointSet")) {
            checkNode(*cpn);
            auto* cp = new ControlPoint(*cpn->attr("name"));
            cfg.points.add(cp);
            for (const Node* d : kids(*cpn, "DegreeOfFreedomSet")) {
                checkNode(*d);
                cp->dofs.add(new DegreeOfFreedom(*d->attr("name"), *d->attr("mts793ControlChannel"),
                                                 *d->attr("mts793ControlMode")));
            }
            for (const Node* f : kids(*cpn, "FeedbackSignalSet")) {
                checkNode(*f);
                cp->feedback.add(new FeedbackSignal(*f->attr("name"), *f->attr("mts793Signal")));
            }
        }
        for (const Node* du : kids(root, "DimensionUnitSet")) {
            checkNode(*du);
            auto* u = new DimensionUnit(*du->attr("dimension"), *du->attr("unit"));
            try {
                cfg.units.add(u);
            } catch (const CsiError& e) {
                delete u;
                throw XmlError{std::string("<DimensionUnit>: ") + e.what(), du->line};
            }
        }
    } catch (const XmlError& e) {
        fail(where + ":" + std::to_string(e.line) + ": " + e.message);
    }
    cfg.fileName = label;
}

// ------------------------------------------------------------------ ramps and profiles

void Ramp::setRampTime(double t) {
    if (!std::isfinite(t)) fail("rampTime must be finite (got " + pythonFloatRepr(t) + ")");
    if (t < 0.0) fail("rampTime must not be negative (got " + pythonFloatRepr(t) + ")");
    time_ = t;
}

void Ramp::setChannelCount(int n) {
    if (n < 0) fail("channelCount must be a non-negative int (got " + std::to_string(n) + ")");
    values_.resize(static_cast<size_t>(n), 0.0);
}

double& Ramp::operator[](int i) {
    if (i < 0 || i >= getChannelCount())
        fail("ramp channel " + std::to_string(i) + " out of range (channel count " +
             std::to_string(getChannelCount()) + ")");
    return values_[static_cast<size_t>(i)];
}

void Profile::setDeltaT(double d) {
    if (!std::isfinite(d) || d <= 0.0) fail("deltaT must be a positive number of seconds (got " + pythonFloatRepr(d) + ")");
    deltaT_ = d;
}

void Profile::setChannelCount(int n) {
    if (n < 0) fail("channelCount must be a non-negative int (got " + std::to_string(n) + ")");
    channels_ = n;
    for (auto& p : points_) p.resize(static_cast<size_t>(n), 0.0);
}

void Profile::setPointCount(int n) {
    if (n < 0) fail("pointCount must be a non-negative int (got " + std::to_string(n) + ")");
    points_.resize(static_cast<size_t>(n), std::vector<double>(static_cast<size_t>(channels_), 0.0));
}

double& Profile::point(int c, int p) {
    if (c < 0 || c >= channels_)
        fail("profile channel " + std::to_string(c) + " out of range (channel count " + std::to_string(channels_) + ")");
    if (p < 0 || p >= getPointCount())
        fail("profile point " + std::to_string(p) + " out of range (point count " + std::to_string(getPointCount()) + ")");
    return points_[static_cast<size_t>(p)][static_cast<size_t>(c)];
}

void Profile::load(Mts::CsiProfileDataType type, const char* datName) {
    std::string path = need(datName, "profile file name");
    std::string text = readFile(path, "profile");
    bool withTime = type == Mts::CsiProfileData_CSVwithTime;
    std::vector<std::vector<double>> rows;
    std::vector<double> times;
    std::istringstream in(text);
    std::string line;
    int lineno = 0;
    while (std::getline(in, line)) {
        ++lineno;
        size_t a = line.find_first_not_of(" \t\r");
        if (a == std::string::npos || line[a] == '#') continue;
        size_t b = line.find_last_not_of(" \t\r");
        std::string body = line.substr(a, b - a + 1);
        std::vector<double> nums;
        std::istringstream cells(body);
        std::string cell;
        while (std::getline(cells, cell, ',')) {
            size_t s = cell.find_first_not_of(" \t");
            size_t e = cell.find_last_not_of(" \t");
            std::string c = s == std::string::npos ? "" : cell.substr(s, e - s + 1);
            double v = 0.0;
            const char* cb = c.data();
            if (!c.empty() && c[0] == '+') ++cb;
            auto r = std::from_chars(cb, c.data() + c.size(), v);
            if (c.empty() || r.ec != std::errc() || r.ptr != c.data() + c.size())
                fail(path + ":" + std::to_string(lineno) + ": not a row of numbers: " + quoted(body));
            if (!std::isfinite(v)) fail(path + ":" + std::to_string(lineno) + ": non-finite value");
            nums.push_back(v);
        }
        if (!body.empty() && body.back() == ',')
            fail(path + ":" + std::to_string(lineno) + ": not a row of numbers: " + quoted(body));
        if (withTime) {
            if (nums.size() < 2) fail(path + ":" + std::to_string(lineno) + ": expected time and at least one channel");
            times.push_back(nums[0]);
            nums.erase(nums.begin());
        }
        if (!rows.empty() && nums.size() != rows[0].size())
            fail(path + ":" + std::to_string(lineno) + ": " + std::to_string(nums.size()) +
                 " channels, earlier rows have " + std::to_string(rows[0].size()));
        rows.push_back(nums);
    }
    double dt = deltaT_;
    if (withTime && times.size() >= 2) {
        dt = times[1] - times[0];
        for (size_t i = 1; i < times.size(); ++i) {
            double step = times[i] - times[i - 1];
            if (dt <= 0.0 || std::fabs(step - dt) > 1e-6 * dt)
                fail(path + ": time column is not evenly spaced at row " + std::to_string(i + 1));
        }
    }
    setDeltaT(dt);
    points_ = rows;
    if (!rows.empty()) channels_ = static_cast<int>(rows[0].size());
}

void Profile::save(Mts::CsiProfileDataType type, const char* datName) {
    std::string path = need(datName, "profile file name");
    bool withTime = type == Mts::CsiProfileData_CSVwithTime;
    std::string text;
    for (size_t i = 0; i < points_.size(); ++i) {
        std::string row;
        if (withTime) row = pythonFloatRepr(static_cast<double>(i + 1) * deltaT_);
        for (double v : points_[i]) {
            if (!row.empty()) row += ',';
            row += pythonFloatRepr(v);
        }
        text += row + "\n";
    }
    writeFileAtomically(path, text, "profile");
}

}  // namespace mtscsi
