// The rod's `advance` (jaxiil/rod/step.py) as one fused CPU kernel, called from JAX through
// the XLA FFI (jaxiil/rod/native/__init__.py builds and registers it).
//
// Same physics, term for term, as the JAX code it mirrors (rod_kernel.h holds the substep;
// each of its functions names its JAX counterpart): position Verlet with the half drifts merged, internal stretch/shear and
// bend/twist, the rigid-body couples, gravity, held external loads, the clamp at a moving
// base, penalty contact with planes and capped cylinders, the analytic damper. What differs is
// only how it runs:
//   - a block of W environments is copied into local memory once, then all n_substeps
//     substeps run on it there (the JAX scan moves every intermediate through memory between
//     XLA's ~200 fusions per substep, and recomputes shared terms inside each of them);
//   - every quantity is a GCC vector of W lanes, one lane per environment, so each line of
//     arithmetic is one SIMD instruction on the batch-minor layout the JAX kernels use;
//   - blocks are shared between threads.
// Rotations take the same Taylor series as jaxiil.rod.math when every lane's angle is small,
// and the exact formula lane by lane otherwise; the two agree to round-off.
//
// Buffers, all of one float type and batch-minor (environments last, B of them), in the
// order jaxiil/rod/native/__init__.py::_arguments lists; results: x, v, Q, omega (before the
// final re-orthonormalisation, which the caller does), the last kick's contact force per
// element, and each cylinder's reaction force and torque.

#include <algorithm>
#include <cstdint>
#include <vector>

#include "rod_kernel.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

using namespace jaxiil_native;

template <class T>
void run_blocks(const Problem<T>& p, int64_t first, int64_t last) {
  constexpr int W = Lanes<T>::W;
  static const Series<T> series;
  const Dims& d = p.d;
  Block<T> blk;
  const int64_t n = d.n;
  blk.f.resize(3 * (n + 1));
  blk.tau.resize(3 * n);
  blk.cf.resize(3 * n);
  blk.rf.resize(3 * d.k_cyl);
  blk.rt.resize(3 * d.k_cyl);
  blk.len.resize(n);
  blk.dil.resize(n);
  blk.tan.resize(3 * n);
  blk.vd.resize(std::max<int64_t>(n - 1, 1));
  for (int64_t block = first; block < last; ++block) {
    const int64_t b0 = block * W, nb = std::min<int64_t>(W, d.B - b0);
    for (int arg = 0; arg < N_ARGS; ++arg)
      blk.a[arg] = Block<T>::load(p.in[arg], rows_of<T>(Arg(arg), d), d.B, b0, nb);
    Rod<T> rod(p, blk, series);
    rod.advance();
    Block<T>::store(blk.a[X], p.out[0], d.B, b0, nb);
    Block<T>::store(blk.a[VEL], p.out[1], d.B, b0, nb);
    Block<T>::store(blk.a[Q], p.out[2], d.B, b0, nb);
    Block<T>::store(blk.a[OMEGA], p.out[3], d.B, b0, nb);
    Block<T>::store(blk.cf, p.out[4], d.B, b0, nb);
    Block<T>::store(blk.rf, p.out[5], d.B, b0, nb);
    Block<T>::store(blk.rt, p.out[6], d.B, b0, nb);
  }
}

template <class T>
ffi::Error run(const Problem<T>& p, int64_t threads) {
  const int64_t blocks = (p.d.B + Lanes<T>::W - 1) / Lanes<T>::W;
  parallel_blocks(blocks, threads, [&p](int64_t a, int64_t b) { run_blocks(p, a, b); });
  return ffi::Error::Success();
}

template <class T>
ffi::Error advance_impl(ffi::RemainingArgs args, ffi::RemainingRets rets, int64_t n_substeps,
                        int64_t rigid_clamp, int64_t flags, int64_t threads) {
  if (args.size() != N_ARGS || rets.size() != 7)
    return ffi::Error::InvalidArgument("jaxiil rod advance: expected 38 arguments and 7 results");
  if (n_substeps < 1) return ffi::Error::InvalidArgument("jaxiil rod advance: n_substeps < 1");
  Problem<T> p;
  for (int i = 0; i < N_ARGS; ++i) {
    auto buf = args.get<ffi::AnyBuffer>(i);
    if (buf.has_error()) return buf.error();
    p.in[i] = static_cast<const T*>(buf->untyped_data());
    if (i == X) {
      auto dims = buf->dimensions();
      if (dims.size() != 3) return ffi::Error::InvalidArgument("x must be (3, n+1, B)");
      p.d.n = dims[1] - 1;
      p.d.B = dims[2];
    }
    if (i == CYL_RADIUS) p.d.k_cyl = buf->dimensions()[0];
    if (i == PLANE_MU) p.d.k_plane = buf->dimensions()[0];
  }
  for (int i = 0; i < 7; ++i) {
    auto buf = rets.get<ffi::AnyBuffer>(i);
    if (buf.has_error()) return buf.error();
    p.out[i] = static_cast<T*>((*buf)->untyped_data());
  }
  if (p.d.n < 2) return ffi::Error::InvalidArgument("a rod needs at least 2 elements");
  p.n_substeps = n_substeps;
  p.rigid_clamp = rigid_clamp != 0;
  p.has_base = flags & 1;
  p.has_node_forces = flags & 2;
  p.has_element_forces = flags & 4;
  p.has_element_torques = flags & 8;
  p.has_element_couples = flags & 16;
  return run(p, threads);
}

}  // namespace

#define JAXIIL_BIND                      \
  ffi::Ffi::Bind()                       \
      .RemainingArgs()                   \
      .RemainingRets()                   \
      .Attr<int64_t>("n_substeps")       \
      .Attr<int64_t>("rigid_clamp")      \
      .Attr<int64_t>("flags")            \
      .Attr<int64_t>("threads")

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxiilRodAdvanceF32, advance_impl<float>, JAXIIL_BIND);
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxiilRodAdvanceF64, advance_impl<double>, JAXIIL_BIND);
