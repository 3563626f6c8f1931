// See json.h.  The parser accepts RFC 8259 JSON only (no NaN/Infinity, no trailing commas) and
// rejects duplicate keys, as the station's own codec does.
#include "json.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <system_error>

namespace mtscsi {

Json Json::boolean(bool b) { Json j; j.kind_ = Bool; j.b_ = b; return j; }
Json Json::integer(long long i) { Json j; j.kind_ = Int; j.i_ = i; return j; }
Json Json::number(double d) { Json j; j.kind_ = Double; j.d_ = d; return j; }
Json Json::string(std::string s) { Json j; j.kind_ = String; j.s_ = std::move(s); return j; }
Json Json::array(std::vector<Json> items) { Json j; j.kind_ = Array; j.items_ = std::move(items); return j; }
Json Json::object() { Json j; j.kind_ = Object; return j; }

Json& Json::set(const std::string& key, Json value) {
    for (auto& m : members_) {
        if (m.first == key) {
            m.second = std::move(value);
            return m.second;
        }
    }
    members_.emplace_back(key, std::move(value));
    return members_.back().second;
}

const Json* Json::find(const std::string& key) const {
    if (kind_ != Object) return nullptr;
    for (const auto& m : members_)
        if (m.first == key) return &m.second;
    return nullptr;
}

Json& Json::push(Json value) {
    items_.push_back(std::move(value));
    return items_.back();
}

// ------------------------------------------------------------------ writing

std::string pythonFloatRepr(double v) {
    if (std::isnan(v)) return "NaN";  // never sent: requests are checked for finite values
    if (std::isinf(v)) return v > 0 ? "Infinity" : "-Infinity";
    char buf[64];
    // shortest round-trip digits, in scientific form: [-]d[.ddd]e[+-]XX
    auto res = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::scientific);
    std::string sci(buf, res.ptr);
    bool neg = false;
    size_t p = 0;
    if (sci[0] == '-') { neg = true; p = 1; }
    size_t e = sci.find('e');
    std::string mant = sci.substr(p, e - p);
    int exp10 = std::stoi(sci.substr(e + 1));
    std::string digits;
    for (char c : mant)
        if (c != '.') digits += c;
    while (digits.size() > 1 && digits.back() == '0') digits.pop_back();
    std::string out = neg ? "-" : "";
    if (exp10 >= -4 && exp10 < 16) {
        int n = static_cast<int>(digits.size());
        if (exp10 < 0) {
            out += "0.";
            out.append(static_cast<size_t>(-exp10 - 1), '0');
            out += digits;
        } else if (exp10 + 1 >= n) {
            out += digits;
            out.append(static_cast<size_t>(exp10 + 1 - n), '0');
            out += ".0";
        } else {
            out += digits.substr(0, static_cast<size_t>(exp10 + 1));
            out += '.';
            out += digits.substr(static_cast<size_t>(exp10 + 1));
        }
    } else {
        out += digits[0];
        if (digits.size() > 1) {
            out += '.';
            out += digits.substr(1);
        }
        char ebuf[16];
        std::snprintf(ebuf, sizeof ebuf, "e%c%02d", exp10 < 0 ? '-' : '+', std::abs(exp10));
        out += ebuf;
    }
    return out;
}

static void appendEscape(std::string& out, unsigned cp) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "\\u%04x", cp);
    out += buf;
}

std::string jsonQuote(const std::string& s) {
    std::string out = "\"";
    size_t i = 0;
    while (i < s.size()) {
        unsigned char c = static_cast<unsigned char>(s[i]);
        if (c < 0x80) {
            switch (c) {
                case '"': out += "\\\""; break;
                case '\\': out += "\\\\"; break;
                case '\n': out += "\\n"; break;
                case '\r': out += "\\r"; break;
                case '\t': out += "\\t"; break;
                case '\b': out += "\\b"; break;
                case '\f': out += "\\f"; break;
                default:
                    if (c < 0x20 || c == 0x7f) appendEscape(out, c);
                    else out += static_cast<char>(c);
            }
            ++i;
            continue;
        }
        // decode one UTF-8 sequence; an invalid byte travels as U+FFFD
        unsigned cp = 0xFFFD;
        size_t len = 1;
        if ((c & 0xE0) == 0xC0) { cp = c & 0x1F; len = 2; }
        else if ((c & 0xF0) == 0xE0) { cp = c & 0x0F; len = 3; }
        else if ((c & 0xF8) == 0xF0) { cp = c & 0x07; len = 4; }
        else len = 0;
        bool ok = len > 0 && i + len <= s.size();
        for (size_t k = 1; ok && k < len; ++k) {
            unsigned char cc = static_cast<unsigned char>(s[i + k]);
            if ((cc & 0xC0) != 0x80) ok = false;
            else cp = (cp << 6) | (cc & 0x3F);
        }
        if (!ok) { cp = 0xFFFD; len = 1; }
        if (cp >= 0x10000) {
            unsigned v = cp - 0x10000;
            appendEscape(out, 0xD800 + (v >> 10));
            appendEscape(out, 0xDC00 + (v & 0x3FF));
        } else {
            appendEscape(out, cp);
        }
        i += len;
    }
    out += '"';
    return out;
}

void Json::dumpTo(std::string& out) const {
    switch (kind_) {
        case Null: out += "null"; break;
        case Bool: out += b_ ? "true" : "false"; break;
        case Int: out += std::to_string(i_); break;
        case Double: out += pythonFloatRepr(d_); break;
        case String: out += jsonQuote(s_); break;
        case Array: {
            out += '[';
            for (size_t k = 0; k < items_.size(); ++k) {
                if (k) out += ',';
                items_[k].dumpTo(out);
            }
            out += ']';
            break;
        }
        case Object: {
            out += '{';
            for (size_t k = 0; k < members_.size(); ++k) {
                if (k) out += ',';
                out += jsonQuote(members_[k].first);
                out += ':';
                members_[k].second.dumpTo(out);
            }
            out += '}';
            break;
        }
    }
}

std::string Json::dump() const {
    std::string out;
    dumpTo(out);
    return out;
}

// ------------------------------------------------------------------ parsing

namespace {

struct Parser {
    const std::string& t;
    size_t p = 0;
    int depth = 0;

    [[noreturn]] void fail(const char* what) const {
        throw std::runtime_error(std::string(what) + " at byte " + std::to_string(p));
    }
    void ws() {
        while (p < t.size() && (t[p] == ' ' || t[p] == '\t' || t[p] == '\n' || t[p] == '\r')) ++p;
    }
    bool lit(const char* word) {
        size_t n = std::strlen(word);
        if (t.compare(p, n, word) == 0) { p += n; return true; }
        return false;
    }
    static void putUtf8(std::string& out, unsigned cp) {
        if (cp < 0x80) out += static_cast<char>(cp);
        else if (cp < 0x800) {
            out += static_cast<char>(0xC0 | (cp >> 6));
            out += static_cast<char>(0x80 | (cp & 0x3F));
        } else if (cp < 0x10000) {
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
    unsigned hex4() {
        if (p + 4 > t.size()) fail("short \\u escape");
        unsigned v = 0;
        for (int k = 0; k < 4; ++k) {
            char c = t[p++];
            v <<= 4;
            if (c >= '0' && c <= '9') v |= static_cast<unsigned>(c - '0');
            else if (c >= 'a' && c <= 'f') v |= static_cast<unsigned>(c - 'a' + 10);
            else if (c >= 'A' && c <= 'F') v |= static_cast<unsigned>(c - 'A' + 10);
            else fail("bad \\u escape");
        }
        return v;
    }
    std::string str() {
        if (t[p] != '"') fail("expected a string");
        ++p;
        std::string out;
        while (true) {
            if (p >= t.size()) fail("unterminated string");
            char c = t[p++];
            if (c == '"') break;
            if (static_cast<unsigned char>(c) < 0x20) fail("control character in string");
            if (c != '\\') { out += c; continue; }
            if (p >= t.size()) fail("unterminated escape");
            char e = t[p++];
            switch (e) {
                case '"': out += '"'; break;
                case '\\': out += '\\'; break;
                case '/': out += '/'; break;
                case 'b': out += '\b'; break;
                case 'f': out += '\f'; break;
                case 'n': out += '\n'; break;
                case 'r': out += '\r'; break;
                case 't': out += '\t'; break;
                case 'u': {
                    unsigned cp = hex4();
                    if (cp >= 0xD800 && cp < 0xDC00 && t.compare(p, 2, "\\u") == 0) {
                        size_t save = p;
                        p += 2;
                        unsigned lo = hex4();
                        if (lo >= 0xDC00 && lo < 0xE000) cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
                        else p = save;
                    }
                    putUtf8(out, cp);
                    break;
                }
                default: fail("bad escape");
            }
        }
        return out;
    }
    Json num() {
        size_t start = p;
        if (t[p] == '-') ++p;
        if (p >= t.size() || !(t[p] >= '0' && t[p] <= '9')) fail("bad number");
        if (t[p] == '0') ++p;
        else while (p < t.size() && t[p] >= '0' && t[p] <= '9') ++p;
        bool isFloat = false;
        if (p < t.size() && t[p] == '.') {
            isFloat = true;
            ++p;
            if (p >= t.size() || !(t[p] >= '0' && t[p] <= '9')) fail("bad number");
            while (p < t.size() && t[p] >= '0' && t[p] <= '9') ++p;
        }
        if (p < t.size() && (t[p] == 'e' || t[p] == 'E')) {
            isFloat = true;
            ++p;
            if (p < t.size() && (t[p] == '+' || t[p] == '-')) ++p;
            if (p >= t.size() || !(t[p] >= '0' && t[p] <= '9')) fail("bad number");
            while (p < t.size() && t[p] >= '0' && t[p] <= '9') ++p;
        }
        const char* b = t.data() + start;
        const char* e = t.data() + p;
        if (!isFloat) {
            long long i = 0;
            auto r = std::from_chars(b, e, i);
            if (r.ec == std::errc() && r.ptr == e) return Json::integer(i);
        }
        double d = 0.0;
        auto r = std::from_chars(b, e, d);
        if (r.ec != std::errc() || r.ptr != e || !std::isfinite(d)) fail("number out of range");
        return Json::number(d);
    }
    Json value() {
        ws();
        if (p >= t.size()) fail("unexpected end");
        if (++depth > 512) fail("nested too deeply");
        Json out;
        char c = t[p];
        if (c == '{') {
            ++p;
            out = Json::object();
            ws();
            if (p < t.size() && t[p] == '}') { ++p; }
            else {
                while (true) {
                    ws();
                    if (p >= t.size()) fail("unexpected end");
                    std::string key = str();
                    if (out.find(key)) fail("duplicate key");
                    ws();
                    if (p >= t.size() || t[p] != ':') fail("expected ':'");
                    ++p;
                    out.set(key, value());
                    ws();
                    if (p < t.size() && t[p] == ',') { ++p; continue; }
                    if (p < t.size() && t[p] == '}') { ++p; break; }
                    fail("expected ',' or '}'");
                }
            }
        } else if (c == '[') {
            ++p;
            out = Json::array();
            ws();
            if (p < t.size() && t[p] == ']') { ++p; }
            else {
                while (true) {
                    out.push(value());
                    ws();
                    if (p < t.size() && t[p] == ',') { ++p; continue; }
                    if (p < t.size() && t[p] == ']') { ++p; break; }
                    fail("expected ',' or ']'");
                }
            }
        } else if (c == '"') {
            out = Json::string(str());
        } else if (lit("true")) {
            out = Json::boolean(true);
        } else if (lit("false")) {
            out = Json::boolean(false);
        } else if (lit("null")) {
            out = Json::null();
        } else if (c == '-' || (c >= '0' && c <= '9')) {
            out = num();
        } else {
            fail("unexpected character");
        }
        --depth;
        return out;
    }
};

}  // namespace

Json Json::parse(const std::string& text) {
    Parser ps{text};
    Json v = ps.value();
    ps.ws();
    if (ps.p != text.size()) ps.fail("trailing characters");
    return v;
}

}  // namespace mtscsi
