#include "snapshot/snapshot.hpp"

#include <fcntl.h>
#include <hdf5.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <mutex>
#include <stdexcept>
#include <utility>
#include <vector>

#include <fmt/format.h>

namespace gl::snapshot {
namespace {

// An HDF5 identifier closed with the function that matches its kind.
class Handle {
 public:
  using Closer = herr_t (*)(hid_t);
  Handle() = default;
  Handle(hid_t id, Closer close) : id_(id), close_(close) {}
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  Handle(Handle&& o) noexcept : id_(std::exchange(o.id_, -1)), close_(o.close_) {}
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = std::exchange(o.id_, -1);
      close_ = o.close_;
    }
    return *this;
  }
  ~Handle() { reset(); }
  void reset() {
    if (id_ >= 0 && close_ != nullptr) close_(id_);
    id_ = -1;
  }
  hid_t get() const noexcept { return id_; }
  hid_t release() noexcept { return std::exchange(id_, -1); }

 private:
  hid_t id_ = -1;
  Closer close_ = nullptr;
};

// HDF5 prints its error stack to stderr by default; the messages here say what failed instead.
void quiet() {
  static const bool once = [] {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    return true;
  }();
  (void)once;
}

[[noreturn]] void fail(const std::string& path, const std::string& what, int err = 0) {
  if (err != 0) {
    throw std::runtime_error(
        fmt::format("snapshot {}: {} failed: {}", path, what, std::strerror(err)));
  }
  throw std::runtime_error(fmt::format("snapshot {}: {} failed", path, what));
}

Handle check(hid_t id, Handle::Closer close, const std::string& path, const std::string& what) {
  if (id < 0) fail(path, what, errno);
  return Handle(id, close);
}

Handle scalar_space() { return Handle(H5Screate(H5S_SCALAR), H5Sclose); }

Handle vlen_string_type() {
  Handle t(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(t.get(), H5T_VARIABLE);
  H5Tset_cset(t.get(), H5T_CSET_UTF8);
  return t;
}

// The states as an HDF5 enumeration, so that a reader sees names (MATLAB, h5dump) or the
// numbers with their mapping (h5py).
Handle state_enum_type() {
  Handle t(H5Tenum_create(H5T_NATIVE_UINT8), H5Tclose);
  for (std::uint8_t v = 0; v < kStateCount; ++v) {
    const std::string name(state_name(v));
    H5Tenum_insert(t.get(), name.c_str(), &v);
  }
  return t;
}

class Writer {
 public:
  explicit Writer(std::string path) : path_(std::move(path)) {}
  const std::string& path() const { return path_; }

  void attr(hid_t obj, const char* name, const std::string& value) {
    const Handle type = vlen_string_type();
    const Handle space = scalar_space();
    const Handle a = check(H5Acreate2(obj, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
                           H5Aclose, path_, fmt::format("attribute {}", name));
    const char* p = value.c_str();
    if (H5Awrite(a.get(), type.get(), &p) < 0)
      fail(path_, fmt::format("attribute {}", name), errno);
  }
  void attr(hid_t obj, const char* name, double value) {
    write_scalar(obj, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &value);
  }
  void attr(hid_t obj, const char* name, std::int64_t value) {
    write_scalar(obj, name, H5T_STD_I64LE, H5T_NATIVE_INT64, &value);
  }

  template <class T>
  Handle dataset(hid_t file, const char* name, hid_t file_type, hid_t mem_type,
                 const std::vector<T>& data, int compression) {
    const hsize_t n = data.size();
    const Handle space = check(H5Screate_simple(1, &n, nullptr), H5Sclose, path_, "dataspace");
    Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
    if (compression > 0 && n > 0) {
      const hsize_t chunk = std::min<hsize_t>(n, 65536);
      H5Pset_chunk(dcpl.get(), 1, &chunk);
      H5Pset_shuffle(dcpl.get());
      H5Pset_deflate(dcpl.get(), static_cast<unsigned>(compression));
    }
    Handle ds =
        check(H5Dcreate2(file, name, file_type, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT),
              H5Dclose, path_, fmt::format("dataset {}", name));
    if (n > 0 && H5Dwrite(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data()) < 0)
      fail(path_, fmt::format("writing dataset {}", name), errno);
    return ds;
  }

 private:
  void write_scalar(hid_t obj, const char* name, hid_t file_type, hid_t mem_type,
                    const void* value) {
    const Handle space = scalar_space();
    const Handle a = check(H5Acreate2(obj, name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT),
                           H5Aclose, path_, fmt::format("attribute {}", name));
    if (H5Awrite(a.get(), mem_type, value) < 0)
      fail(path_, fmt::format("attribute {}", name), errno);
  }

  std::string path_;
};

void write_record(Writer& w, hid_t group, const lock::AttemptRecord& r) {
  w.attr(group, "attempt", static_cast<std::int64_t>(r.attempt));
  w.attr(group, "strategy", std::string(lock::to_string(r.strategy)));
  w.attr(group, "mode", std::string(lock::to_string(r.mode)));
  w.attr(group, "outcome", std::string(lock::to_string(r.outcome)));
  w.attr(group, "reason", std::string(lock::to_string(r.reason)));
  const std::pair<const char*, double> numbers[] = {
      {"ratio", r.ratio},
      {"v1_m_s", r.v1_m_s},
      {"v2_m_s", r.v2_m_s},
      {"t_peak_ratio1", r.t_peak_ratio1},
      {"t_peak_ratio2", r.t_peak_ratio2},
      {"a0_m_s2", r.a0_m_s2},
      {"gain_ratio", r.gain_ratio},
      {"tau1_s", r.tau1_s},
      {"tau2_s", r.tau2_s},
      {"tau3_s", r.tau3_s},
      {"vd_m_s", r.vd_m_s},
      {"t_start_s", r.t_start_s},
      {"t_second_s", r.t_second_s},
      {"t_engage_s", r.t_engage_s},
      {"t_end_s", r.t_end_s},
  };
  for (const auto& [name, v] : numbers) w.attr(group, name, v);
}

// The parameter table as a compound dataset: name, value, unit, source.
struct ParamRow {
  const char* name;
  double value;
  const char* unit;
  const char* source;
};

Handle param_type(hid_t str) {
  Handle t(H5Tcreate(H5T_COMPOUND, sizeof(ParamRow)), H5Tclose);
  H5Tinsert(t.get(), "name", HOFFSET(ParamRow, name), str);
  H5Tinsert(t.get(), "value", HOFFSET(ParamRow, value), H5T_NATIVE_DOUBLE);
  H5Tinsert(t.get(), "unit", HOFFSET(ParamRow, unit), str);
  H5Tinsert(t.get(), "source", HOFFSET(ParamRow, source), str);
  return t;
}

// --- reading -------------------------------------------------------------------------------

class Reader {
 public:
  explicit Reader(std::string path) : path_(std::move(path)) {}

  bool has_attr(hid_t obj, const char* name) const { return H5Aexists(obj, name) > 0; }

  std::string str(hid_t obj, const char* name) const {
    const Handle a = open_attr(obj, name);
    const Handle type = vlen_string_type();
    char* p = nullptr;
    if (H5Aread(a.get(), type.get(), &p) < 0)
      fail(path_, fmt::format("reading attribute {}", name));
    std::string out = p != nullptr ? p : "";
    H5free_memory(p);
    return out;
  }
  double num(hid_t obj, const char* name) const {
    double v = 0.0;
    const Handle a = open_attr(obj, name);
    if (H5Aread(a.get(), H5T_NATIVE_DOUBLE, &v) < 0)
      fail(path_, fmt::format("reading attribute {}", name));
    return v;
  }
  std::int64_t integer(hid_t obj, const char* name) const {
    std::int64_t v = 0;
    const Handle a = open_attr(obj, name);
    if (H5Aread(a.get(), H5T_NATIVE_INT64, &v) < 0)
      fail(path_, fmt::format("reading attribute {}", name));
    return v;
  }

  template <class T>
  std::vector<T> dataset(hid_t file, const char* name, hid_t mem_type) const {
    const Handle ds = open_dataset(file, name);
    const Handle space(H5Dget_space(ds.get()), H5Sclose);
    const hssize_t n = H5Sget_simple_extent_npoints(space.get());
    if (n < 0) fail(path_, fmt::format("dataset {} extent", name));
    std::vector<T> out(static_cast<std::size_t>(n));
    if (n > 0 && H5Dread(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
      fail(path_, fmt::format("reading dataset {}", name));
    return out;
  }

  Handle open_dataset(hid_t file, const char* name) const {
    if (H5Lexists(file, name, H5P_DEFAULT) <= 0)
      throw std::runtime_error(fmt::format("snapshot {}: no dataset {}", path_, name));
    return check(H5Dopen2(file, name, H5P_DEFAULT), H5Dclose, path_,
                 fmt::format("dataset {}", name));
  }

 private:
  Handle open_attr(hid_t obj, const char* name) const {
    if (!has_attr(obj, name))
      throw std::runtime_error(fmt::format("snapshot {}: no attribute {}", path_, name));
    return check(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose, path_,
                 fmt::format("attribute {}", name));
  }
  std::string path_;
};

template <class E>
E parse_enum(const std::string& path, const char* what, const std::string& text, E last) {
  for (auto v = 0; v <= static_cast<int>(last); ++v) {
    if (lock::to_string(static_cast<E>(v)) == text) return static_cast<E>(v);
  }
  throw std::runtime_error(fmt::format("snapshot {}: {} '{}' is not known", path, what, text));
}

Snapshot read_file(const std::string& path, hid_t root);

}  // namespace

std::string_view to_string(Trigger t) noexcept {
  switch (t) {
    case Trigger::kAttempt:
      return "attempt";
    case Trigger::kLockLoss:
      return "lock_loss";
    case Trigger::kFault:
      return "fault";
    case Trigger::kRequest:
      return "request";
  }
  return "unknown";
}

std::optional<Trigger> parse_trigger(std::string_view s) noexcept {
  for (auto t : {Trigger::kAttempt, Trigger::kLockLoss, Trigger::kFault, Trigger::kRequest})
    if (to_string(t) == s) return t;
  return std::nullopt;
}

// Debian's HDF5 is not built thread-safe: one call into it at a time in this process.
std::mutex& hdf5_mutex() {
  static std::mutex m;
  return m;
}

void write_hdf5(const std::string& path, const Snapshot& s, int compression) {
  const std::lock_guard<std::mutex> one_at_a_time(hdf5_mutex());
  quiet();
  const std::size_t n = s.size();
  if (s.trans_V.size() != n || s.out_V.size() != n || s.state.size() != n || s.marks.size() != n ||
      s.safe.size() != n) {
    throw std::invalid_argument(fmt::format("snapshot {}: channels of different lengths", path));
  }
  if (!(s.sample_rate_hz > 0.0)) {
    throw std::invalid_argument(
        fmt::format("snapshot {}: sample rate {} Hz", path, s.sample_rate_hz));
  }
  if (compression < 0 || compression > 9 ||
      (compression > 0 && H5Zfilter_avail(H5Z_FILTER_DEFLATE) <= 0)) {
    throw std::invalid_argument(
        fmt::format("snapshot {}: compression {} is not available; valid: 0 (none) to 9 (deflate)",
                    path, compression));
  }
  errno = 0;
  Writer w(path);
  // The file is made in memory (HDF5's core driver, no backing store) and written out here:
  // HDF5 1.10 leaves a half-closed file behind when a write or close fails on the disk (a full
  // disk), which crashes the process when the library shuts down. In memory nothing can fail
  // but allocation; the disk's errors are then ours to report, and a partial file ours to remove.
  const Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  H5Pset_fapl_core(fapl.get(), std::size_t{1} << 20, false);
  Handle file = check(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get()), H5Fclose,
                      path, "creating the file in memory");
  const hid_t root = file.get();
  w.attr(root, "format", std::string("guidelock snapshot"));
  w.attr(root, "format_version", static_cast<std::int64_t>(Snapshot::kFormatVersion));
  w.attr(root, "id", s.id);
  w.attr(root, "trigger", std::string(to_string(s.trigger)));
  w.attr(root, "note", s.note);
  w.attr(root, "cavity", s.context.cavity);
  w.attr(root, "backend", s.context.backend);
  w.attr(root, "version", s.context.version);
  w.attr(root, "boot", s.context.boot);
  w.attr(root, "source", s.context.source);
  w.attr(root, "created_utc", s.created_utc);
  w.attr(root, "sample_rate_hz", s.sample_rate_hz);
  w.attr(root, "first_sample", s.first_sample);
  w.attr(root, "t0_s", s.t0_s());
  w.attr(root, "trigger_sample", s.trigger_sample);
  w.attr(root, "trigger_time_s", s.trigger_time_s());
  w.attr(root, "pre_s", s.pre_s);
  w.attr(root, "post_s", s.post_s);
  w.attr(root, "param_revision", static_cast<std::int64_t>(s.context.param_revision));

  struct Channel {
    const char* name;
    const std::vector<float>* data;
    const char* description;
  };
  const Channel channels[] = {
      {"pdh_V", &s.pdh_V, "PDH error signal at the ADC"},
      {"trans_V", &s.trans_V, "transmitted power signal at the ADC"},
      {"out_V", &s.out_V, "actuator command written to the DAC"},
  };
  for (const auto& c : channels) {
    const Handle ds =
        w.dataset(root, c.name, H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, *c.data, compression);
    w.attr(ds.get(), "units", std::string("V"));
    w.attr(ds.get(), "sample_rate_hz", s.sample_rate_hz);
    w.attr(ds.get(), "t0_s", s.t0_s());
    w.attr(ds.get(), "description", std::string(c.description));
  }
  {
    const Handle type = state_enum_type();
    const Handle ds = w.dataset(root, "state", type.get(), type.get(), s.state, compression);
    w.attr(ds.get(), "units", std::string(""));
    w.attr(ds.get(), "sample_rate_hz", s.sample_rate_hz);
    w.attr(ds.get(), "description",
           std::string("controller state after the sample (an enumeration)"));
  }
  {
    const Handle ds =
        w.dataset(root, "marks", H5T_STD_U8LE, H5T_NATIVE_UINT8, s.marks, compression);
    w.attr(ds.get(), "units", std::string("bits"));
    w.attr(ds.get(), "sample_rate_hz", s.sample_rate_hz);
    w.attr(ds.get(), "description",
           std::string("what the controller did at the sample: 1 PDH zero crossing seen, 2 passage "
                       "measured, 4 a planned force edge within this sample's command (pulse "
                       "edges), 8 servo engaged, 16 attempt record completed"));
  }
  {
    const Handle ds = w.dataset(root, "safe", H5T_STD_U8LE, H5T_NATIVE_UINT8, s.safe, compression);
    w.attr(ds.get(), "units", std::string(""));
    w.attr(ds.get(), "sample_rate_hz", s.sample_rate_hz);
    w.attr(ds.get(), "description",
           std::string("1: the loop held the output at zero (safe state)"));
  }
  if (s.record) {
    const Handle g = check(H5Gcreate2(root, "attempt", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
                           H5Gclose, path, "group attempt");
    write_record(w, g.get(), *s.record);
  }
  {
    const Handle str = vlen_string_type();
    const Handle type = param_type(str.get());
    std::vector<ParamRow> rows;
    rows.reserve(s.context.parameters.size());
    for (const auto& p : s.context.parameters)
      rows.push_back({p.name.c_str(), p.value, p.unit.c_str(), p.source.c_str()});
    const Handle ds = w.dataset(root, "parameters", type.get(), type.get(), rows, 0);
    w.attr(ds.get(), "revision", static_cast<std::int64_t>(s.context.param_revision));
    w.attr(ds.get(), "description", std::string("the parameter set in force (Parameters topic)"));
  }
  if (H5Fflush(root, H5F_SCOPE_GLOBAL) < 0) fail(path, "flushing the file");
  const ssize_t size = H5Fget_file_image(root, nullptr, 0);
  if (size <= 0) fail(path, "taking the file's image");
  std::vector<unsigned char> image(static_cast<std::size_t>(size));
  if (H5Fget_file_image(root, image.data(), image.size()) != size)
    fail(path, "taking the file's image");
  file.reset();

  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) fail(path, "creating the file", errno);
  std::size_t done = 0;
  while (done < image.size()) {
    const ssize_t wrote = ::write(fd, image.data() + done, image.size() - done);
    if (wrote < 0 && errno == EINTR) continue;
    if (wrote <= 0) {
      const int err = wrote < 0 ? errno : ENOSPC;
      ::close(fd);
      ::unlink(path.c_str());
      fail(path, "writing the file", err);
    }
    done += static_cast<std::size_t>(wrote);
  }
  if (::close(fd) != 0) {
    const int err = errno;
    ::unlink(path.c_str());
    fail(path, "closing the file", err);
  }
}

Snapshot read_hdf5(const std::string& path) {
  const std::lock_guard<std::mutex> one_at_a_time(hdf5_mutex());
  quiet();
  const Handle file =
      check(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose, path, "opening the file");
  return read_file(path, file.get());
}

Snapshot read_hdf5_image(std::span<const unsigned char> bytes, const std::string& name) {
  const std::lock_guard<std::mutex> one_at_a_time(hdf5_mutex());
  quiet();
  if (bytes.empty()) throw std::runtime_error(fmt::format("snapshot {}: no bytes", name));
  const Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  H5Pset_fapl_core(fapl.get(), std::size_t{1} << 20, false);
  // HDF5 copies the image (the default callbacks): `bytes` is only read.
  if (H5Pset_file_image(fapl.get(), const_cast<unsigned char*>(bytes.data()), bytes.size()) < 0)
    fail(name, "taking the image");
  const Handle file =
      check(H5Fopen(name.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose, name, "opening the image");
  return read_file(name, file.get());
}

namespace {

Snapshot read_file(const std::string& path, hid_t root) {
  Reader r(path);
  if (!r.has_attr(root, "format") || r.str(root, "format") != "guidelock snapshot")
    throw std::runtime_error(fmt::format("snapshot {}: not a guidelock snapshot", path));
  const auto version = r.integer(root, "format_version");
  if (version != Snapshot::kFormatVersion) {
    throw std::runtime_error(
        fmt::format("snapshot {}: format version {} is not known (this build "
                    "reads {})",
                    path, version, Snapshot::kFormatVersion));
  }
  Snapshot s;
  s.id = r.str(root, "id");
  const auto trigger = parse_trigger(r.str(root, "trigger"));
  if (!trigger) throw std::runtime_error(fmt::format("snapshot {}: unknown trigger", path));
  s.trigger = *trigger;
  s.note = r.str(root, "note");
  s.context.cavity = r.str(root, "cavity");
  s.context.backend = r.str(root, "backend");
  s.context.version = r.str(root, "version");
  s.context.boot = r.str(root, "boot");
  s.context.source = r.str(root, "source");
  s.created_utc = r.str(root, "created_utc");
  s.sample_rate_hz = r.num(root, "sample_rate_hz");
  s.first_sample = r.integer(root, "first_sample");
  s.trigger_sample = r.integer(root, "trigger_sample");
  s.pre_s = r.num(root, "pre_s");
  s.post_s = r.num(root, "post_s");
  s.context.param_revision = static_cast<std::uint32_t>(r.integer(root, "param_revision"));
  s.pdh_V = r.dataset<float>(root, "pdh_V", H5T_NATIVE_FLOAT);
  s.trans_V = r.dataset<float>(root, "trans_V", H5T_NATIVE_FLOAT);
  s.out_V = r.dataset<float>(root, "out_V", H5T_NATIVE_FLOAT);
  s.state = r.dataset<std::uint8_t>(root, "state", H5T_NATIVE_UINT8);
  s.marks = r.dataset<std::uint8_t>(root, "marks", H5T_NATIVE_UINT8);
  s.safe = r.dataset<std::uint8_t>(root, "safe", H5T_NATIVE_UINT8);
  const std::size_t n = s.pdh_V.size();
  if (s.trans_V.size() != n || s.out_V.size() != n || s.state.size() != n || s.marks.size() != n ||
      s.safe.size() != n)
    throw std::runtime_error(fmt::format("snapshot {}: channels of different lengths", path));

  if (H5Lexists(root, "attempt", H5P_DEFAULT) > 0) {
    const Handle g = check(H5Gopen2(root, "attempt", H5P_DEFAULT), H5Gclose, path, "group attempt");
    lock::AttemptRecord rec;
    const hid_t gid = g.get();
    rec.attempt = static_cast<std::uint32_t>(r.integer(gid, "attempt"));
    rec.strategy = parse_enum(path, "strategy", r.str(gid, "strategy"), lock::Strategy::kModel);
    rec.mode = parse_enum(path, "mode", r.str(gid, "mode"), lock::Mode::kDecel);
    rec.outcome = parse_enum(path, "outcome", r.str(gid, "outcome"), lock::Outcome::kDeclined);
    rec.reason = parse_enum(path, "reason", r.str(gid, "reason"), lock::AbortReason::kFault);
    rec.ratio = r.num(gid, "ratio");
    rec.v1_m_s = r.num(gid, "v1_m_s");
    rec.v2_m_s = r.num(gid, "v2_m_s");
    rec.t_peak_ratio1 = r.num(gid, "t_peak_ratio1");
    rec.t_peak_ratio2 = r.num(gid, "t_peak_ratio2");
    rec.a0_m_s2 = r.num(gid, "a0_m_s2");
    rec.gain_ratio = r.num(gid, "gain_ratio");
    rec.tau1_s = r.num(gid, "tau1_s");
    rec.tau2_s = r.num(gid, "tau2_s");
    rec.tau3_s = r.num(gid, "tau3_s");
    rec.vd_m_s = r.num(gid, "vd_m_s");
    rec.t_start_s = r.num(gid, "t_start_s");
    rec.t_second_s = r.num(gid, "t_second_s");
    rec.t_engage_s = r.num(gid, "t_engage_s");
    rec.t_end_s = r.num(gid, "t_end_s");
    s.record = rec;
  }
  {
    const Handle str = vlen_string_type();
    const Handle type = param_type(str.get());
    const Handle ds = r.open_dataset(root, "parameters");
    const Handle space(H5Dget_space(ds.get()), H5Sclose);
    const hssize_t np = H5Sget_simple_extent_npoints(space.get());
    std::vector<ParamRow> rows(static_cast<std::size_t>(std::max<hssize_t>(np, 0)));
    if (!rows.empty() &&
        H5Dread(ds.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, rows.data()) < 0)
      fail(path, "reading dataset parameters");
    for (const auto& row : rows) {
      s.context.parameters.push_back({row.name != nullptr ? row.name : "", row.value,
                                      row.unit != nullptr ? row.unit : "",
                                      row.source != nullptr ? row.source : ""});
    }
    if (!rows.empty()) H5Dvlen_reclaim(type.get(), space.get(), H5P_DEFAULT, rows.data());
  }
  return s;
}

}  // namespace

}  // namespace gl::snapshot
