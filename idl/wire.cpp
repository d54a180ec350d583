#include "idl/wire.hpp"

#include <cstdint>
#include <cstring>
#include <string_view>

namespace gl::dds {
namespace {

class Walker {
 public:
  Walker(std::span<const unsigned char> data, bool little, std::size_t max_align)
      : data_(data), little_(little), max_align_(max_align) {}

  bool u32(std::uint32_t& v) {
    if (!align(4) || pos_ + 4 > data_.size()) return false;
    const unsigned char* p = data_.data() + pos_;
    v = little_ ? (std::uint32_t{p[0]} | std::uint32_t{p[1]} << 8 | std::uint32_t{p[2]} << 16 |
                   std::uint32_t{p[3]} << 24)
                : (std::uint32_t{p[3]} | std::uint32_t{p[2]} << 8 | std::uint32_t{p[1]} << 16 |
                   std::uint32_t{p[0]} << 24);
    pos_ += 4;
    return true;
  }
  bool skip8() {
    if (!align(8) || pos_ + 8 > data_.size()) return false;
    pos_ += 8;
    return true;
  }
  // A string: its length (with the terminating NUL), then the bytes. `nul` is set when a NUL
  // comes before the last byte.
  bool string(bool& nul) {
    std::uint32_t n = 0;
    if (!u32(n) || n == 0 || n > data_.size() - pos_) return false;
    const unsigned char* p = data_.data() + pos_;
    nul = std::memchr(p, 0, n - 1) != nullptr;
    pos_ += n;
    return true;
  }

 private:
  bool align(std::size_t a) {
    if (a > max_align_) a = max_align_;
    const std::size_t pad = (a - pos_ % a) % a;
    if (pos_ + pad > data_.size()) return false;
    pos_ += pad;
    return true;
  }

  std::span<const unsigned char> data_;
  bool little_;
  std::size_t max_align_;
  std::size_t pos_ = 0;  // from the end of the encapsulation header (CDR aligns from there)
};

}  // namespace

WireFinding check_command_strings(std::span<const unsigned char> serialized) {
  const WireFinding malformed{WireCheck::kMalformed, {}};
  if (serialized.size() < 4) return malformed;
  // Encapsulation identifiers: 0x0000/0x0001 CDR (XCDR1) big/little endian, 0x0006/0x0007
  // PLAIN_CDR2 (XCDR2 of a final type).
  const unsigned id = unsigned{serialized[0]} << 8 | serialized[1];
  bool little = false;
  std::size_t max_align = 8;
  switch (id) {
    case 0x0000:
    case 0x0001:
      little = id == 0x0001;
      break;
    case 0x0006:
    case 0x0007:
      little = id == 0x0007;
      max_align = 4;
      break;
    default:
      return malformed;
  }
  const bool xcdr2 = max_align == 4;
  Walker w(serialized.subspan(4), little, max_align);
  bool nul = false;
  std::uint32_t u = 0;
  const auto str = [&](const char* member) -> std::optional<WireFinding> {
    if (!w.string(nul)) return malformed;
    if (nul) return WireFinding{WireCheck::kNul, member};
    return std::nullopt;
  };
  if (auto f = str("cavity")) return *f;
  if (auto f = str("client")) return *f;
  if (!w.skip8()) return malformed;  // correlation
  if (!w.u32(u)) return malformed;   // kind
  if (auto f = str("strategy")) return *f;
  if (auto f = str("mode")) return *f;
  if (!w.skip8()) return malformed;  // ratio
  // settings: a sequence of a non-primitive type carries a DHEADER (its size) in XCDR2.
  if (xcdr2 && !w.u32(u)) return malformed;
  std::uint32_t n = 0;
  if (!w.u32(n)) return malformed;
  for (std::uint32_t i = 0; i < n; ++i) {
    if (!w.string(nul)) return malformed;
    if (nul) return WireFinding{WireCheck::kNul, "settings[" + std::to_string(i) + "].name"};
    if (!w.skip8()) return malformed;  // value
  }
  if (!w.skip8()) return malformed;  // valid_until_ns
  if (auto f = str("snapshot")) return *f;
  return {};
}

}  // namespace gl::dds
