// Two doubles side by side, the simulator's one vector type (GCC/Clang vector extension:
// element-wise IEEE arithmetic, SSE2 on x86-64, NEON on AArch64; lanes are rearranged with
// __builtin_shufflevector, which both compilers have). The per-sample arithmetic runs
// pairs of independent quantities in its lanes; each lane is bit for bit the scalar result.
#pragma once

namespace gl::sim {

using Lanes = double __attribute__((vector_size(16)));

}  // namespace gl::sim
