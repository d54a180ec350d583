// /metrics of guidelock-console: the followed cavities' Status in Prometheus' text format
// (prometheus-cpp's families and serializer), names after Prometheus' conventions: the prefix
// guidelock_, base units (seconds), counters ending in _total, one label `cavity`.
#pragma once

#include <string>
#include <vector>

#include <prometheus/metric_family.h>

#include "clients/console/model.hpp"

namespace gl::console {

// The families of every followed cavity (model locked by the caller).
std::vector<prometheus::MetricFamily> cavity_metrics(const Model& m, Clock::time_point now);

// The text exposition of `families`.
std::string metrics_text(const std::vector<prometheus::MetricFamily>& families);

}  // namespace gl::console
