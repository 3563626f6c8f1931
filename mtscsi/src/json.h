// The JSON of the CSI line protocol (docs/csi-protocol.md §2): a small value type, a strict
// parser for the station's lines and a writer whose bytes equal vcontroller.csi's encoder
// (Python json.dumps with ensure_ascii, separators "," and ":", floats as repr), so a request
// from C++ and the same request from Python are the same line.
#ifndef MTSCSI_JSON_H
#define MTSCSI_JSON_H

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace mtscsi {

class Json {
public:
    enum Kind { Null, Bool, Int, Double, String, Array, Object };

    Json() = default;
    static Json null() { return Json(); }
    static Json boolean(bool b);
    static Json integer(long long i);
    static Json number(double d);
    static Json string(std::string s);
    static Json array(std::vector<Json> items = {});
    static Json object();

    Kind kind() const { return kind_; }
    bool isNull() const { return kind_ == Null; }
    bool isNumber() const { return kind_ == Int || kind_ == Double; }

    bool asBool() const { return b_; }
    long long asInt() const { return kind_ == Int ? i_ : static_cast<long long>(d_); }
    double asDouble() const { return kind_ == Int ? static_cast<double>(i_) : d_; }
    const std::string& asString() const { return s_; }
    const std::vector<Json>& items() const { return items_; }
    std::vector<Json>& items() { return items_; }
    const std::vector<std::pair<std::string, Json>>& members() const { return members_; }

    // Object members keep their insertion order (the order Python writes keyword arguments).
    Json& set(const std::string& key, Json value);
    const Json* find(const std::string& key) const;
    Json& push(Json value);

    std::string dump() const;
    static Json parse(const std::string& text);  // throws std::runtime_error

private:
    Kind kind_ = Null;
    bool b_ = false;
    long long i_ = 0;
    double d_ = 0.0;
    std::string s_;
    std::vector<Json> items_;
    std::vector<std::pair<std::string, Json>> members_;

    void dumpTo(std::string& out) const;
};

// Python's repr(float): the shortest digits that read back as the same double, written
// fixed when the decimal exponent is in [-4, 16) and as d.ddde+XX otherwise.
std::string pythonFloatRepr(double v);

// json.dumps' ensure_ascii string form, quotes included.
std::string jsonQuote(const std::string& utf8);

}  // namespace mtscsi

#endif
