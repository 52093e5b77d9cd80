// Small geometry helpers shared by the kernels and the neighbour structures.
#pragma once

#include <cmath>
#include <cstddef>
#include <limits>
#if defined(__SSE2__)
#include <immintrin.h>
#endif

// The paired list kernel (kernels.h) needs SSE2 for its vectors *and* for scalar double
// arithmetic (x86-64; not 32-bit x87 builds, whose excess precision would round the scalar
// kernel differently), so that the two kernels are bitwise one.
#if defined(__SSE2__) && (defined(__SSE2_MATH__) || defined(__x86_64__) || defined(_M_X64))
#define EDMD_PAIRED_KERNEL 1
#else
#define EDMD_PAIRED_KERNEL 0
#endif

// The pair kernel is the hot loop's body: inlined into each of its loops, whatever the
// compiler's size heuristics say (GCC left the clock-generic list variant as a call).
#if defined(__GNUC__)
#define EDMD_INLINE inline __attribute__((always_inline))
#else
#define EDMD_INLINE inline
#endif

namespace edmd {
namespace detail {
constexpr double kInf = std::numeric_limits<double>::infinity();
// Cells are a hair wider than a diameter so a pair can only touch across one cell
// boundary even when rounding leaves a centre a few ulps outside its cell.
constexpr double kCellMin = 1.0 + 1e-9;
constexpr int kOneImageCells = 4;  // cells along an axis for the one-image pair kernel (setup_grid)

// Round to nearest (ties to even) without a libm call: exact for |v| < 2^51, and unlike
// std::nearbyint it inlines on baseline x86-64. Needs IEEE semantics (no -ffast-math).
inline double round_nearest(double v) {
    constexpr double kMagic = 6755399441055744.0;  // 1.5 * 2^52
    return (v + kMagic) - kMagic;
}

// sqrt(max(x, 0)) without a branch: compilers turn std::max before a square root into a
// jump round it, which the branch-free pair kernel must not have.
inline double sqrt_clamped(double x) {
#if defined(__SSE2__)
    __m128d v = _mm_max_sd(_mm_set_sd(x), _mm_setzero_pd());
    return _mm_cvtsd_f64(_mm_sqrt_sd(v, v));
#else
    return std::sqrt(std::max(x, 0.0));
#endif
}

// Wrap into [0, l): idempotent, so wrapping a wrapped state changes nothing.
inline double wrap(double x, double l) {
    double w = x - l * std::floor(x / l);
    if (w < 0.0) w += l;
    if (!(w < l)) w = 0.0;
    return w;
}

// Later root of z0 + v t - g t^2 / 2 = zb (descending crossing), dz = z0 - zb.
inline double descending_root(double dz, double v, double g) {
    double disc = v * v + 2.0 * g * dz;
    if (disc < 0.0) return v > 0.0 ? v / g : 0.0;  // apex below zb: rounding overlap
    double s = std::sqrt(disc);
    return v < 0.0 ? 2.0 * dz / (s - v) : (v + s) / g;
}
}  // namespace detail
}  // namespace edmd
