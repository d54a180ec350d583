// A full-rate snapshot: the window of every sample around one event (an attempt's end, a lock
// loss, a fault, a request), with what is needed to read it without guidelock: the channels and
// their units and sample rate, the attempt record, the parameters in force, and where it came
// from. Stored as one HDF5 file per event (layout in docs/snapshots.md); this is the file's
// in-memory form, written and read with the HDF5 C library.
//
// Not real-time code: the RT loop only fills rt::SampleHistory; the copy and the file are made
// on another thread (snapshot/taker.hpp). Debian's HDF5 is built without its thread-safety
// option: these functions take one lock of their own around every use of it (a study's trial
// threads write at once), and nothing else in a process that calls them may use HDF5.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "lock/types.hpp"

namespace gl::snapshot {

// What made the snapshot.
enum class Trigger : std::uint8_t {
  kAttempt,   // an attempt ended (locked, aborted, decel measured)
  kLockLoss,  // a held lock was lost
  kFault,     // the loop entered its safe state
  kRequest,   // an operator asked (guidelockctl snapshot)
};
std::string_view to_string(Trigger t) noexcept;
std::optional<Trigger> parse_trigger(std::string_view s) noexcept;

// One parameter in force: the rows of lock.* and servo.* as Parameters publishes them.
struct ParameterValue {
  std::string name;  // "lock.a_act_m_s2"
  double value = 0.0;
  std::string unit;
  std::string source;  // default | file | derived | calibrated | set
};

// Who made it: the cavity, the backend, the daemon's release and run, the parameter set.
struct Context {
  std::string cavity;
  std::string backend;
  std::string version;                // "0.1.0 (git 4c2febf0a1b2)"
  std::string boot;                   // the daemon run's id (Status.boot); empty for a study
  std::string source = "guidelockd";  // guidelockd | guidelock-sim
  std::uint32_t param_revision = 0;
  std::vector<ParameterValue> parameters;
};

struct Snapshot {
  static constexpr int kFormatVersion = 1;

  std::string id;  // the file's stem: unique per cavity, ordered by time
  Trigger trigger = Trigger::kRequest;
  std::string note;  // what the trigger said ("lock lost", a fault code, ...)
  double sample_rate_hz = 0.0;
  std::int64_t first_sample = 0;  // controller sample index of the first sample
  std::int64_t trigger_sample = 0;
  double pre_s = 0.0;  // requested window before and after the trigger [s]
  double post_s = 0.0;
  std::string created_utc;                    // ISO 8601, when the file was made
  std::optional<lock::AttemptRecord> record;  // the attempt the event belongs to
  Context context;

  // The channels, one value per sample.
  std::vector<float> pdh_V;
  std::vector<float> trans_V;
  std::vector<float> out_V;
  std::vector<std::uint8_t> state;  // lock::State
  std::vector<std::uint8_t> marks;  // lock::mark:: bits
  std::vector<std::uint8_t> safe;   // 1 where the loop held the output at zero

  std::size_t size() const noexcept { return pdh_V.size(); }
  double t0_s() const noexcept { return static_cast<double>(first_sample) / sample_rate_hz; }
  double trigger_time_s() const noexcept {
    return static_cast<double>(trigger_sample) / sample_rate_hz;
  }
};

// Writes `s` to `path` (replacing it), deflate-compressed at `compression` 1-9 (0: none).
// Throws std::runtime_error naming the path and what failed (errno's text when there is one).
// The lock::mark bits of sample i worth drawing: all of them but the PDH crossings of a locked
// cavity, which its noise makes at every zero of the error signal and nothing acts on (a plot
// of a lock would show dozens). What plot-snapshot and the console draw.
inline std::uint8_t drawn_marks(const Snapshot& s, std::size_t i) noexcept {
  const bool locked =
      i < s.state.size() && s.state[i] == static_cast<std::uint8_t>(lock::State::kLocked);
  return static_cast<std::uint8_t>(s.marks[i] & (locked ? ~lock::mark::kCrossing : 0xff));
}

void write_hdf5(const std::string& path, const Snapshot& s, int compression = 0);

// Reads a file written by write_hdf5 (or by anything that follows docs/snapshots.md).
// Throws std::runtime_error naming the path and the missing or malformed part.
Snapshot read_hdf5(const std::string& path);
// The same from the bytes of such a file (a fetched one), without writing it anywhere; `name`
// stands for the file in messages.
Snapshot read_hdf5_image(std::span<const unsigned char> bytes, const std::string& name);

}  // namespace gl::snapshot
