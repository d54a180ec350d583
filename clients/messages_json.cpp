#include "clients/messages_json.hpp"

#include <cmath>

namespace gl::client {

using json = nlohmann::json;

json json_number(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

json status_json(const gl_msg_Status& s) {
  json aborts = json::object();
  for (std::uint32_t i = 0; i < s.aborts._length; ++i) {
    aborts[s.aborts._buffer[i].reason] = s.aborts._buffer[i].count;
  }
  json backend_counters = json::object();
  for (std::uint32_t i = 0; i < s.backend_counters._length; ++i) {
    backend_counters[s.backend_counters._buffer[i].reason] = s.backend_counters._buffer[i].count;
  }
  return json{
      {"cavity", s.cavity},
      {"host", s.host},
      {"pid", s.pid},
      {"version", s.version},
      {"boot", s.boot},
      {"rt_alive", s.rt_alive},
      {"rt_stalled_s", s.rt_stalled_s},
      {"state", s.state},
      {"strategy", s.strategy},
      {"mode", s.mode},
      {"armed", s.armed},
      {"locked", s.locked},
      {"safe_state", s.safe_state},
      {"fault", s.fault},
      {"ratio", json_number(s.ratio)},
      {"param_revision", s.param_revision},
      {"attempts", s.attempts},
      {"locks", s.locks},
      {"decel_trials", s.decel_trials},
      {"lock_losses", s.lock_losses},
      {"faults", s.faults},
      {"aborts", aborts},
      {"loop",
       {{"wake_latency_p50_us", json_number(s.loop.wake_latency_p50_us)},
        {"wake_latency_p99_us", json_number(s.loop.wake_latency_p99_us)},
        {"wake_latency_p999_us", json_number(s.loop.wake_latency_p999_us)},
        {"wake_latency_max_us", json_number(s.loop.wake_latency_max_us)},
        {"exec_time_p50_us", json_number(s.loop.exec_time_p50_us)},
        {"exec_time_p99_us", json_number(s.loop.exec_time_p99_us)},
        {"exec_time_max_us", json_number(s.loop.exec_time_max_us)},
        {"cycles", s.loop.cycles},
        {"overruns", s.loop.overruns},
        {"missed_blocks", s.loop.missed_blocks},
        {"rt_page_faults", s.loop.rt_page_faults},
        {"telemetry_dropped", s.loop.telemetry_dropped},
        {"records_dropped", s.loop.records_dropped},
        {"log_dropped", s.loop.log_dropped},
        {"results_dropped", s.loop.results_dropped}}},
      {"backend",
       {{"name", s.backend},
        {"ok", s.backend_ok},
        {"health", s.backend_health},
        {"link_up", s.backend_link_up},
        {"counters", backend_counters}}},
      {"controller_time_s", s.controller_time_s},
      {"uptime_s", s.uptime_s},
      {"tracked", tracked_json(s.tracked)},
  };
}

json tracked_json(const gl_msg_TrackedScale& t) {
  const auto drift = [](double tracked, double configured) {
    return configured != 0.0 ? json_number(tracked / configured - 1.0) : json(nullptr);
  };
  return json{
      {"tracking", t.tracking},
      {"trans_max_V",
       {{"value", t.trans_max_V},
        {"sigma", t.trans_max_sigma},
        {"source", t.trans_max_source},
        {"configured", t.trans_max_configured_V},
        {"drift",
         drift(t.trans_max_V - t.trans_offset_V, t.trans_max_configured_V - t.trans_offset_V)}}},
      {"trans_offset_V",
       {{"value", t.trans_offset_V},
        {"sigma_V", t.trans_offset_sigma_V},
        {"source", t.offset_source}}},
      {"pdh_offset_V",
       {{"value", t.pdh_offset_V}, {"sigma_V", t.pdh_offset_sigma_V}, {"source", t.offset_source}}},
      {"pdh_gain_V_per_m",
       {{"value", t.pdh_gain_V_per_m},
        {"sigma", t.pdh_gain_sigma},
        {"source", t.pdh_gain_source},
        {"configured", t.pdh_gain_configured_V_per_m},
        {"drift", drift(t.pdh_gain_V_per_m, t.pdh_gain_configured_V_per_m)}}},
      {"actuator_ratio",
       {{"value", t.actuator_ratio}, {"sigma", t.actuator_sigma}, {"source", t.actuator_source}}},
      {"line",
       {{"hz", t.line_hz},
        {"loop_gain", t.loop_gain_at_line > 0.0 ? json(t.loop_gain_at_line) : json(nullptr)},
        {"phase_deg", t.line_phase_deg}}},
      {"measurements",
       {{"passages", t.passages},
        {"lock_chunks", t.lock_chunks},
        {"lines", t.lines},
        {"darks", t.darks},
        {"refused", t.refused}}},
      {"warning", t.warning},
  };
}

json event_json(const gl_msg_LockEvent& e) {
  return json{{"cavity", e.cavity},
              {"boot", e.boot},
              {"attempt", e.attempt},
              {"strategy", e.strategy},
              {"mode", e.mode},
              {"outcome", e.outcome},
              {"reason", e.reason},
              {"ratio", json_number(e.ratio)},
              {"v1_m_s", json_number(e.v1_m_s)},
              {"v2_m_s", json_number(e.v2_m_s)},
              {"t_peak_ratio1", json_number(e.t_peak_ratio1)},
              {"t_peak_ratio2", json_number(e.t_peak_ratio2)},
              {"a0_m_s2", json_number(e.a0_m_s2)},
              {"tau1_s", json_number(e.tau1_s)},
              {"tau2_s", json_number(e.tau2_s)},
              {"tau3_s", json_number(e.tau3_s)},
              {"vd_m_s", json_number(e.vd_m_s)},
              {"t_start_s", json_number(e.t_start_s)},
              {"t_second_s", json_number(e.t_second_s)},
              {"t_engage_s", json_number(e.t_engage_s)},
              {"t_end_s", json_number(e.t_end_s)},
              {"gain_ratio", json_number(e.gain_ratio)}};
}

}  // namespace gl::client
