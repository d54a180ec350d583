// Fuzz target of the DSK bridge parser (rt/dsk/protocol.hpp): arbitrary bytes, fed in chunks
// the input itself chooses, must never crash, read outside the parser's data, or yield a frame
// that is not exactly what an encoder would write for its header and payload.
//
// libFuzzer's entry point: `make fuzz` builds it with clang -fsanitize=fuzzer,address; the test
// suite links it with dsk_fuzz_driver.cpp (a seeded mutation driver) under ASan and UBSan and
// runs it for a bounded time.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "rt/dsk/protocol.hpp"

namespace {

using namespace gl::rt::dsk;

[[noreturn]] void violated(const char* what) {
  __builtin_printf("dsk_parser_fuzz: invariant violated: %s\n", what);
  std::abort();
}

void check_frame(const Frame& f) {
  if (f.payload.size() != f.header.length) violated("payload size differs from header length");
  if (f.payload.size() > kMaxPayloadBytes) violated("payload larger than the protocol allows");
  // Decoders accept exactly the sizes of their type and never read beyond.
  switch (f.header.type) {
    case FrameType::kAdc: {
      gl::rt::AdcFrame s[kMaxBlockSize];
      const std::size_t n = f.payload.size() / 4;
      if (n == 0 || n > static_cast<std::size_t>(kMaxBlockSize) || !decode_adc(f.payload, {s, n}))
        violated("ADC frame with an undecodable payload");
      break;
    }
    case FrameType::kDac:
    case FrameType::kDacHold: {
      std::int16_t c[kMaxBlockSize];
      const std::size_t n = f.payload.size() / 2;
      if (n == 0 || n > static_cast<std::size_t>(kMaxBlockSize) || !decode_dac(f.payload, {c, n}))
        violated("DAC frame with an undecodable payload");
      break;
    }
    case FrameType::kHello: {
      Hello h;
      if (!decode_hello(f.payload, h)) violated("HELLO with a wrong size");
      break;
    }
    case FrameType::kConfig: {
      Config c;
      if (!decode_config(f.payload, c)) violated("CONFIG with a wrong size");
      break;
    }
    case FrameType::kHeartbeat: {
      Heartbeat h;
      if (!decode_heartbeat(f.payload, h)) violated("HEARTBEAT with a wrong size");
      break;
    }
    case FrameType::kError: {
      ErrorReport e;
      if (!decode_error(f.payload, e)) violated("ERROR with a wrong size");
      break;
    }
    default:
      violated("a frame of an unknown type was accepted");
  }
  // Re-encoding the header and payload gives a frame that parses to the same thing.
  static std::uint8_t buf[kMaxFrameBytes];
  const std::size_t n = encode_frame(buf, f.header, f.payload);
  if (n != frame_bytes(f.payload.size())) violated("accepted frame cannot be re-encoded");
  Parser again;
  again.feed({buf, n});
  Frame g;
  if (again.next(g) != ParseEvent::kFrame || g.header.seq != f.header.seq ||
      g.header.sample_index != f.header.sample_index ||
      std::memcmp(g.payload.data(), f.payload.data(), f.payload.size()) != 0)
    violated("re-encoded frame does not parse back to itself");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static Parser p;  // one parser across inputs too: leftovers must be harmless
  if (size == 0) return 0;
  const std::size_t chunk = 1 + data[0] % 97;
  std::size_t off = 1;
  while (off < size) {
    const std::size_t n = chunk < size - off ? chunk : size - off;
    const std::size_t took = p.feed({data + off, n});
    off += took;
    if (p.buffered() > Parser::kCapacity) violated("buffer overrun");
    Frame f;
    int events = 0;
    for (ParseEvent e = p.next(f); e != ParseEvent::kNeedMore; e = p.next(f)) {
      if (e == ParseEvent::kFrame) check_frame(f);
      if (++events > 100000) violated("next() does not make progress");
    }
    // After kNeedMore there is always room: a full buffer would hold a complete frame.
    if (took == 0 && p.write_area().empty()) violated("parser stuck with a full buffer");
  }
  if (data[0] & 0x80) p.reset();
  return 0;
}
