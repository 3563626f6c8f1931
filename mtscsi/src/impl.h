// The concrete classes behind MtsCsi.h.  Internal to libMtsCsiCom.so: programs see only the
// interfaces, so these may change without breaking code compiled against the header.
#ifndef MTSCSI_IMPL_H
#define MTSCSI_IMPL_H

#include <memory>
#include <string>
#include <vector>

#include "MtsCsi.h"
#include "json.h"

namespace mtscsi {

// Every failure of the library: the message is the station's when the station refused.
class CsiError : public Mts::ICsiException {
public:
    explicit CsiError(std::string message) : message_(std::move(message)) {}
    const char* what() const override { return message_.c_str(); }

private:
    std::string message_;
};

[[noreturn]] void fail(const std::string& message);

// Python-style quoting of a name in messages ('Ch 1'), as vcontroller.csi writes them.
std::string quoted(const std::string& s);

// An owning list with the ICsi*List operations.
template <class I, class T>
class OwnedList {
public:
    int count() const { return static_cast<int>(items_.size()); }
    void clear() { items_.clear(); }
    void append(I* item, const char* what) {
        if (item == nullptr) fail(std::string("cannot add a null ") + what);
        T* typed = dynamic_cast<T*>(item);
        if (typed == nullptr) fail(std::string("this ") + what + " was not made by CsiFactory");
        for (const auto& it : items_)
            if (it.get() == typed) fail(std::string("this ") + what + " is already in the list");
        items_.emplace_back(typed);
    }
    size_t index(int i, const char* listName) const {
        int n = count();
        if (i < 0 || i >= n)
            fail("index " + std::to_string(i) + " out of range for " + listName + " of " +
                 std::to_string(n));
        return static_cast<size_t>(i);
    }
    void erase(int i, const char* listName) { items_.erase(items_.begin() + static_cast<long>(index(i, listName))); }
    void move(int from, int to, const char* listName) {
        size_t a = index(from, listName), b = index(to, listName);
        std::unique_ptr<T> item = std::move(items_[a]);
        items_.erase(items_.begin() + static_cast<long>(a));
        items_.insert(items_.begin() + static_cast<long>(b), std::move(item));
    }
    T& at(int i, const char* listName) { return *items_[index(i, listName)]; }
    const T& at(int i, const char* listName) const { return *items_[index(i, listName)]; }
    const std::vector<std::unique_ptr<T>>& all() const { return items_; }

private:
    std::vector<std::unique_ptr<T>> items_;
};

class DegreeOfFreedom : public Mts::ICsiDegreeOfFreedom {
public:
    std::string name, channel, mode;
    DegreeOfFreedom() = default;
    DegreeOfFreedom(std::string n, std::string c, std::string m)
        : name(std::move(n)), channel(std::move(c)), mode(std::move(m)) {}
    const char* getName() const override { return name.c_str(); }
    void setName(const char* v) override;
    const char* getMts793ControlChannel() const override { return channel.c_str(); }
    void setMts793ControlChannel(const char* v) override;
    const char* getMts793ControlMode() const override { return mode.c_str(); }
    void setMts793ControlMode(const char* v) override;
};

class DegreeOfFreedomList : public Mts::ICsiDegreeOfFreedomList {
public:
    OwnedList<Mts::ICsiDegreeOfFreedom, DegreeOfFreedom> list;
    int count() const override { return list.count(); }
    void erase(int index) override { list.erase(index, "DegreeOfFreedomList"); }
    void clear() override { list.clear(); }
    void add(Mts::ICsiDegreeOfFreedom* dof) override { list.append(dof, "degree of freedom"); }
    void move(int a, int b) override { list.move(a, b, "DegreeOfFreedomList"); }
    Mts::ICsiDegreeOfFreedom& operator[](int index) override { return list.at(index, "DegreeOfFreedomList"); }
};

class FeedbackSignal : public Mts::ICsiFeedbackSignal {
public:
    std::string name, signal;
    FeedbackSignal() = default;
    FeedbackSignal(std::string n, std::string s) : name(std::move(n)), signal(std::move(s)) {}
    const char* getName() const override { return name.c_str(); }
    void setName(const char* v) override;
    const char* getMts793Signal() const override { return signal.c_str(); }
    void setMts793Signal(const char* v) override;
};

class FeedbackSignalList : public Mts::ICsiFeedbackSignalList {
public:
    OwnedList<Mts::ICsiFeedbackSignal, FeedbackSignal> list;
    int count() const override { return list.count(); }
    void erase(int index) override { list.erase(index, "FeedbackSignalList"); }
    void clear() override { list.clear(); }
    void add(Mts::ICsiFeedbackSignal* s) override { list.append(s, "feedback signal"); }
    void move(int a, int b) override { list.move(a, b, "FeedbackSignalList"); }
    Mts::ICsiFeedbackSignal& operator[](int index) override { return list.at(index, "FeedbackSignalList"); }
};

class ControlPoint : public Mts::ICsiControlPoint {
public:
    std::string name;
    DegreeOfFreedomList dofs;
    FeedbackSignalList feedback;
    ControlPoint() = default;
    explicit ControlPoint(std::string n) : name(std::move(n)) {}
    const char* getName() const override { return name.c_str(); }
    void setName(const char* v) override;
    Mts::ICsiDegreeOfFreedomList& getDegreesOfFreedom() override { return dofs; }
    Mts::ICsiFeedbackSignalList& getFeedbackSignals() override { return feedback; }
};

class ControlPointList : public Mts::ICsiControlPointList {
public:
    OwnedList<Mts::ICsiControlPoint, ControlPoint> list;
    int count() const override { return list.count(); }
    void erase(int index) override { list.erase(index, "ControlPointList"); }
    void clear() override { list.clear(); }
    void add(Mts::ICsiControlPoint* cp) override { list.append(cp, "control point"); }
    void move(int a, int b) override { list.move(a, b, "ControlPointList"); }
    Mts::ICsiControlPoint& operator[](int index) override { return list.at(index, "ControlPointList"); }
};

class DimensionUnit : public Mts::ICsiDimensionUnit {
public:
    std::string dimension, unit;
    DimensionUnit() = default;
    DimensionUnit(std::string d, std::string u) : dimension(std::move(d)), unit(std::move(u)) {}
    const char* getDimension() const override { return dimension.c_str(); }
    void setDimension(const char* v) override;
    const char* getUnit() const override { return unit.c_str(); }
    void setUnit(const char* v) override;
};

// Dimensions match as the station matches them: by case-folded name, "Volts" = "Voltage".
std::string dimensionKey(const std::string& dimension);

class DimensionUnitList : public Mts::ICsiDimensionUnitList {
public:
    OwnedList<Mts::ICsiDimensionUnit, DimensionUnit> list;
    int count() const override { return list.count(); }
    void erase(int index) override { list.erase(index, "DimensionUnitList"); }
    void clear() override { list.clear(); }
    void add(Mts::ICsiDimensionUnit* du) override;
    Mts::ICsiDimensionUnit& operator[](const char* dimName) override;
    Mts::ICsiDimensionUnit& operator[](int index) override { return list.at(index, "DimensionUnitList"); }
    DimensionUnit* findDimension(const std::string& dimension) const;
};

class Configuration : public Mts::ICsiConfiguration {
public:
    std::string name, version = "1.0", fileName;
    ControlPointList points;
    DimensionUnitList units;

    const char* getName() const override { return name.c_str(); }
    void setName(const char* v) override;
    const char* getFileName() const override { return fileName.c_str(); }
    void setFileName(const char* v) override;
    void clear() override;
    void load(const char* cfgName) override;
    void save(const char* cfgName) override;
    Mts::ICsiControlPointList& getControlPoints() override { return points; }
    Mts::ICsiDimensionUnitList& getDimensionUnits() override { return units; }

    // the station address an .mtscs may name (attribute vcontrollerAddress of <Configuration>)
    std::string address;

    void copyFrom(const Configuration& other);
    void check() const;  // OpenFresco's checks: >= 1 control point, each with a DOF and feedback
    int dofCount() const;
    int feedbackCount() const;
    Json toJson() const;  // the wire form of docs/csi-protocol.md §6
    std::string toXml() const;
};

// Parse .mtscs text; errors are "label:line: problem".
void parseMtscs(const std::string& text, const std::string& label, Configuration& out);

class Ramp : public Mts::ICsiRamp {
public:
    double getRampTime() const override { return time_; }
    void setRampTime(double time) override;
    int getChannelCount() const override { return static_cast<int>(values_.size()); }
    void setChannelCount(int n) override;
    bool getWaitUntilCompletion() const override { return wait_; }
    void setWaitUntilCompletion(bool block) override { wait_ = block; }
    double& operator[](int index) override;
    const std::vector<double>& values() const { return values_; }

private:
    double time_ = 0.0;
    bool wait_ = false;
    std::vector<double> values_;
};

class Profile : public Mts::ICsiProfile {
public:
    bool getWaitUntilCompletion() const override { return wait_; }
    void setWaitUntilCompletion(bool block) override { wait_ = block; }
    double getDeltaT() const override { return deltaT_; }
    void setDeltaT(double deltaT) override;
    int getChannelCount() const override { return channels_; }
    void setChannelCount(int channels) override;
    int getPointCount() const override { return static_cast<int>(points_.size()); }
    void setPointCount(int points) override;
    double& point(int chanIndex, int ptIndex) override;
    void clear() override { points_.clear(); }
    void load(Mts::CsiProfileDataType dataType, const char* datName) override;
    void save(Mts::CsiProfileDataType dataType, const char* datName) override;
    const std::vector<std::vector<double>>& points() const { return points_; }

private:
    bool wait_ = false;
    double deltaT_ = 0.01;
    int channels_ = 0;
    std::vector<std::vector<double>> points_;  // [point][channel]
};

}  // namespace mtscsi

#endif
