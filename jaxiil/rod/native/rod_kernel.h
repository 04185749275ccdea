// The rod's substep on a block of W environments, one SIMD lane per environment: the pieces
// the fused kernels share (advance.cc here; the blind-grasp env's coupled substeps include it
// too). Same physics, term for term, as the JAX code each function names; see advance.cc for
// why it is written this way.
//
// Layout: a Block holds each of the kernel's 38 buffers (Arg) for its W environments as
// (rows, W) lane vectors, rows the product of the component and element axes in the buffer's
// own order; Rod<T> reads and writes them in place. A caller that couples the rod to other
// bodies writes the loads (NODE_FORCES, ELEMENT_FORCES, ...) and the cylinders (CYL_*) into
// the block before each kick.

#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#if defined(__AVX512F__)
#include <immintrin.h>
#endif
#include <thread>
#include <vector>

namespace jaxiil_native {

template <class T>
struct Lanes;
template <>
struct Lanes<float> {
  static constexpr int W = 16;
  typedef float V __attribute__((vector_size(64)));
};
template <>
struct Lanes<double> {
  static constexpr int W = 8;
  typedef double V __attribute__((vector_size(64)));
};

// ---------------------------------------------------------------------------------------
// lane-wise helpers
template <class V>
inline V vmax(V a, V b) { return a > b ? a : b; }
template <class V>
inline V vmin(V a, V b) { return a < b ? a : b; }
template <class T, class V = typename Lanes<T>::V>
inline V splat(T s) { return V{} + s; }
template <class T, class V = typename Lanes<T>::V>
inline V vsqrt(V a) {
  V r;
  for (int l = 0; l < Lanes<T>::W; ++l) r[l] = std::sqrt(a[l]);
  return r;
}
template <class T, class V = typename Lanes<T>::V>
inline T lane_max(V a) {
  T m = a[0];
  for (int l = 1; l < Lanes<T>::W; ++l) m = std::max(m, a[l]);
  return m;
}

// whether any lane of a comparison's mask is set. With AVX-512 one test into a mask register
// (the env's kernel asks this ~100 times a substep, to skip terms that are zero in every
// lane); elsewhere the mask's 64 bytes folded as 8 integers.
template <class M>
inline bool any_lane(M mask) {
  static_assert(sizeof(M) == 64, "64-byte lane vectors");
#if defined(__AVX512F__)
  const __m512i bits = (__m512i)mask;
  return _mm512_test_epi64_mask(bits, bits) != 0;
#else
  typedef long long L __attribute__((vector_size(64)));
  L bits = (L)mask;
  long long r = 0;
  for (int i = 0; i < 8; ++i) r |= bits[i];
  return r != 0;
#endif
}

// The length of vectors of squared length `sq` and its inverse, lane-wise: (sqrt(sq),
// 1 / sqrt(sq)). In float64 exactly that (a square root and a division). In float32 with
// AVX-512, the 14-bit reciprocal square root refined by one Newton step (relative error
// ~2^-23, a float32 ulp or two): the divider unit does one square root or division per ~10
// cycles, and the env's tendons need both for every routing segment of every substep. Where
// `sq` is 0 the inverse is not finite on either path (and the float32 norm is NaN).
template <class T, class V = typename Lanes<T>::V>
inline void norm_and_inverse(V sq, V& norm, V& inv) {
#if defined(__AVX512F__)
  if constexpr (sizeof(T) == 4) {
    const V r0 = (V)_mm512_rsqrt14_ps((__m512)sq);
    const V half_sq = T(0.5) * sq;
    const V r = r0 * (T(1.5) - half_sq * r0 * r0);
    inv = r;
    norm = sq * r;
    return;
  }
#endif
  norm = vsqrt<T>(sq);
  inv = T(1) / norm;
}

template <class V>
struct V3 {
  V c[3];
  V& operator[](int i) { return c[i]; }
  const V& operator[](int i) const { return c[i]; }
};
template <class V>
inline V3<V> operator+(const V3<V>& a, const V3<V>& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
template <class V>
inline V3<V> operator-(const V3<V>& a, const V3<V>& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
template <class V>
inline V3<V> operator*(const V& s, const V3<V>& a) { return {s * a[0], s * a[1], s * a[2]}; }
template <class V>
inline V dot(const V3<V>& a, const V3<V>& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
template <class V>
inline V3<V> cross(const V3<V>& a, const V3<V>& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}

// Taylor coefficients, as jaxiil.rod.math builds them (rounded to T as JAX does)
template <class T>
struct Series {
  T cos_[8], sinc[8], cosc[8], asinc[11];
  Series() {
    double f[24];
    f[0] = 1.0;
    for (int i = 1; i < 24; ++i) f[i] = f[i - 1] * i;
    for (int k = 0; k < 8; ++k) {
      double sgn = (k % 2) ? -1.0 : 1.0;
      cos_[k] = T(sgn / f[2 * k]);
      sinc[k] = T(sgn / f[2 * k + 1]);
      cosc[k] = T(sgn / f[2 * k + 2]);
    }
    for (int k = 0; k < 11; ++k)
      asinc[k] = T(f[2 * k] / (std::pow(4.0, k) * f[k] * f[k] * (2 * k + 1)));
  }
};
template <class T, class V, int N>
inline V horner(V x, const T (&c)[N]) {
  V out = splat<T>(c[N - 1]);
  for (int k = N - 2; k >= 0; --k) out = out * x + c[k];
  return out;
}

constexpr double kExpPolyMaxSq = 0.25;                      // math._EXP_POLY_MAX_SQ
template <class T> constexpr double kLogPolyMaxSq = 0.25;   // math._LOG_POLY_MAX_SQ[4]
template <> constexpr double kLogPolyMaxSq<double> = 0.01;  // math._LOG_POLY_MAX_SQ[8]

// math.rotation_matrix(theta) applied as in math.rotate_directors: Q <- exp([-theta]x) Q,
// in place on the nine director components q[a*3+b] (row a = director a).
template <class T, class V>
inline void rotate(const Series<T>& s, V* q[9], V3<V> theta) {
  constexpr int W = Lanes<T>::W;
  V x = -theta[0], y = -theta[1], z = -theta[2];
  V t2 = x * x + y * y + z * z;
  V c = horner(t2, s.cos_), sn = horner(t2, s.sinc), k = horner(t2, s.cosc);
  if (!(lane_max<T>(t2) < T(kExpPolyMaxSq))) {
    for (int l = 0; l < W; ++l) {
      if (t2[l] < T(kExpPolyMaxSq)) continue;
      T t = std::sqrt(t2[l]), cl = std::cos(t);
      c[l] = cl;
      sn[l] = std::sin(t) / t;
      k[l] = (T(1) - cl) / t2[l];
    }
  }
  V r[9] = {c + k * x * x, k * x * y - sn * z, k * x * z + sn * y,
            k * y * x + sn * z, c + k * y * y, k * y * z - sn * x,
            k * z * x - sn * y, k * z * y + sn * x, c + k * z * z};
  V out[9];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      out[i * 3 + j] = r[i * 3] * *q[j] + r[i * 3 + 1] * *q[3 + j] + r[i * 3 + 2] * *q[6 + j];
  for (int i = 0; i < 9; ++i) *q[i] = out[i];
}

// math.relative_rotation_vector(Q_next, Q_prev): phi with Q_next = exp(-[phi]x) Q_prev
template <class T, class V>
inline V3<V> log_relative(const Series<T>& s, V* const qn[9], V* const qp[9]) {
  constexpr int W = Lanes<T>::W;
  auto e = [&](int a, int b) {
    return *qn[a * 3] * *qp[b * 3] + *qn[a * 3 + 1] * *qp[b * 3 + 1] + *qn[a * 3 + 2] * *qp[b * 3 + 2];
  };
  V trace = e(0, 0) + e(1, 1) + e(2, 2);
  V3<V> vee = {e(2, 1) - e(1, 2), e(0, 2) - e(2, 0), e(1, 0) - e(0, 1)};
  V sin_sq = T(0.25) * dot(vee, vee);
  V cos_t = T(0.5) * (trace - T(1));
  const T limit = T(kLogPolyMaxSq<T>);
  V ratio = horner(sin_sq, s.asinc);
  bool all_small = true;
  for (int l = 0; l < W; ++l) all_small &= (sin_sq[l] < limit) && (cos_t[l] > T(0));
  if (!all_small) {
    for (int l = 0; l < W; ++l) {
      if ((sin_sq[l] < limit) && (cos_t[l] > T(0))) continue;
      T sin_t = std::sqrt(sin_sq[l]);
      T t = std::atan2(sin_t, cos_t[l]);
      ratio[l] = t / (sin_t < T(1e-30) ? T(1) : sin_t);
    }
  }
  V h = T(-0.5) * ratio;
  return {h * vee[0], h * vee[1], h * vee[2]};
}

// contact._friction: regularised Coulomb force opposing v_t
template <class T, class V>
inline V3<V> friction(const V3<V>& v_t, V f_n, V mu, V gamma) {
  V sq = dot(v_t, v_t);
  auto is_zero_v = sq < T(1e-24);  // safe_norm's eps^2
  V speed = is_zero_v ? splat<T>(0) : vsqrt<T>(is_zero_v ? splat<T>(1) : sq);
  V mag = vmin(mu * f_n, gamma * speed);
  V inv = mag / (speed > T(0) ? speed : splat<T>(1));
  return {-inv * v_t[0], -inv * v_t[1], -inv * v_t[2]};
}

// contact._normal_force
template <class T, class V>
inline V normal_force(V pen, V v_n, V k, V c) {
  return pen > T(0) ? vmax(k * pen - c * v_n, splat<T>(0)) : splat<T>(0);
}

// ---------------------------------------------------------------------------------------
struct Dims {
  int64_t n, B, k_cyl, k_plane;
};

// Global buffers (batch-minor, B lanes) and what the caller asked for.
template <class T>
struct Problem {
  Dims d;
  const T* in[38];
  T* out[7];
  int64_t n_substeps;
  bool rigid_clamp, has_base, has_node_forces, has_element_forces, has_element_torques,
      has_element_couples;
};

// argument indices (keep in step with `_arguments` in jaxiil/rod/native/__init__.py)
enum Arg {
  X, VEL, Q, OMEGA,
  REST_LENGTHS, REST_VORONOI, RADIUS, ELEMENT_MASS, NODE_MASS, INERTIA, SHEAR, BEND,
  REST_SIGMA, REST_KAPPA, DAMPING, GRAVITY, DT,
  BASE_POS, BASE_DIR, BASE_VEL, BASE_OMEGA,
  NODE_FORCES, ELEMENT_FORCES, ELEMENT_TORQUES, ELEMENT_COUPLES,
  K_CONTACT, C_CONTACT, FRICTION_DAMPING,
  CYL_CENTER, CYL_AXIS, CYL_RADIUS, CYL_HALF, CYL_MU, CYL_VEL, CYL_OMEGA,
  PLANE_POINT, PLANE_NORMAL, PLANE_MU,
  N_ARGS
};
static_assert(N_ARGS == 38, "argument list");

// One block of W environments in local memory: each array is (rows, W) with rows the
// product of the component and element axes, in the buffer's own order.
template <class T>
struct Block {
  using V = typename Lanes<T>::V;
  static constexpr int W = Lanes<T>::W;
  std::vector<V> a[N_ARGS];
  std::vector<V> f, tau, cf, rf, rt;  // node forces, torques, contact forces, reactions
  // scratch per element / Voronoi node
  std::vector<V> len, dil, tan, vd, kappa, couple;

  static std::vector<V> load(const T* src, int64_t rows, int64_t B, int64_t b0, int64_t nb) {
    std::vector<V> dst(rows);
    for (int64_t r = 0; r < rows; ++r)
      for (int l = 0; l < W; ++l) dst[r][l] = src[r * B + b0 + std::min<int64_t>(l, nb - 1)];
    return dst;
  }
  static void store(const std::vector<V>& src, T* dst, int64_t B, int64_t b0, int64_t nb) {
    for (size_t r = 0; r < src.size(); ++r)
      for (int64_t l = 0; l < nb; ++l) dst[r * B + b0 + l] = src[r][l];
  }
};

template <class T>
int64_t rows_of(Arg arg, const Dims& d) {
  const int64_t n = d.n, kc = d.k_cyl, kp = d.k_plane;
  switch (arg) {
    case X: case VEL: case NODE_FORCES: return 3 * (n + 1);
    case Q: return 9 * n;
    case OMEGA: case INERTIA: case SHEAR: case REST_SIGMA: case ELEMENT_FORCES:
    case ELEMENT_TORQUES: case ELEMENT_COUPLES: return 3 * n;
    case REST_LENGTHS: case RADIUS: case ELEMENT_MASS: return n;
    case REST_VORONOI: return n - 1;
    case NODE_MASS: return n + 1;
    case BEND: case REST_KAPPA: return 3 * (n - 1);
    case DAMPING: case DT: case K_CONTACT: case C_CONTACT: case FRICTION_DAMPING: return 1;
    case GRAVITY: case BASE_POS: case BASE_VEL: case BASE_OMEGA: return 3;
    case BASE_DIR: return 9;
    case CYL_CENTER: case CYL_AXIS: case CYL_VEL: case CYL_OMEGA: return 3 * kc;
    case CYL_RADIUS: case CYL_HALF: case CYL_MU: return kc;
    case PLANE_POINT: case PLANE_NORMAL: return 3 * kp;
    case PLANE_MU: return kp;
    default: return 0;
  }
}

template <class T>
class Rod {
 public:
  using V = typename Lanes<T>::V;
  static constexpr int W = Lanes<T>::W;

  Rod(const Problem<T>& p, Block<T>& b, const Series<T>& s) : p_(p), b_(b), s_(s), n_(p.d.n) {}

  // accessors into the block: component c of node/element i
  V& x(int c, int64_t i) { return b_.a[X][c * (n_ + 1) + i]; }
  V& v(int c, int64_t i) { return b_.a[VEL][c * (n_ + 1) + i]; }
  V& q(int a, int c, int64_t i) { return b_.a[Q][(a * 3 + c) * n_ + i]; }
  V& w(int c, int64_t i) { return b_.a[OMEGA][c * n_ + i]; }
  V& e(Arg arg, int64_t i) { return b_.a[arg][i]; }              // (m,) arrays
  V& e3(Arg arg, int c, int64_t m, int64_t i) { return b_.a[arg][c * m + i]; }  // (3, m)

  V3<V> node3(Arg arg, int64_t i) { return {x_of(arg, 0, i), x_of(arg, 1, i), x_of(arg, 2, i)}; }
  V& x_of(Arg arg, int c, int64_t i) { return b_.a[arg][c * (n_ + 1) + i]; }

  void q_ptrs(int64_t i, V* out[9]) {
    for (int a = 0; a < 3; ++a)
      for (int c = 0; c < 3; ++c) out[a * 3 + c] = &q(a, c, i);
  }

  // --- the base (boundary.advance_base): pose after tau at constant rates
  struct Base {
    V3<V> pos, vel, om;
    V dir[9];
  };
  Base base_start() {
    Base bs;
    for (int c = 0; c < 3; ++c) {
      bs.pos[c] = b_.a[BASE_POS][c];
      bs.vel[c] = b_.a[BASE_VEL][c];
      bs.om[c] = b_.a[BASE_OMEGA][c];
    }
    for (int i = 0; i < 9; ++i) bs.dir[i] = b_.a[BASE_DIR][i];
    return bs;
  }
  void advance_base(Base& bs, V tau) {
    bs.pos = bs.pos + tau * bs.vel;
    V* ptr[9];
    for (int i = 0; i < 9; ++i) ptr[i] = &bs.dir[i];
    rotate(s_, ptr, tau * bs.om);
  }

  // --- integrator.kinematic_half, then the clamp's pose (boundary.clamp_node / clamp_pose)
  void drift(V tau, const Base* bs) {
    for (int c = 0; c < 3; ++c)
      for (int64_t i = 0; i <= n_; ++i) x(c, i) = x(c, i) + tau * v(c, i);
    for (int64_t i = 0; i < n_; ++i) {
      V* ptr[9];
      q_ptrs(i, ptr);
      rotate(s_, ptr, tau * V3<V>{w(0, i), w(1, i), w(2, i)});
    }
    if (bs) {
      for (int c = 0; c < 3; ++c) x(c, 0) = bs->pos[c];
      if (p_.rigid_clamp)
        for (int a = 0; a < 3; ++a)
          for (int c = 0; c < 3; ++c) q(a, c, 0) = bs->dir[a * 3 + c];
    }
  }

  // --- step._kick: forces at the midpoint, velocities advanced by dt, damped, clamped
  void kick(V dt, V decay, const Base* bs, bool want_info) {
    const int64_t n = n_;
    auto& f = b_.f;
    auto& tau = b_.tau;
    auto& len = b_.len;
    auto& dil = b_.dil;
    auto& tan = b_.tan;
    // geometry.geometry
    for (int64_t i = 0; i < n; ++i) {
      V3<V> edge = {x(0, i + 1) - x(0, i), x(1, i + 1) - x(1, i), x(2, i + 1) - x(2, i)};
      V l = vsqrt<T>(dot(edge, edge));
      len[i] = l;
      for (int c = 0; c < 3; ++c) tan[c * n + i] = edge[c] / l;
      dil[i] = l / e(REST_LENGTHS, i);
    }
    for (int64_t j = 0; j + 1 < n; ++j)
      b_.vd[j] = T(0.5) * (len[j + 1] + len[j]) / e(REST_VORONOI, j);
    // gravity (loads.gravity) and held loads (loads.external)
    for (int c = 0; c < 3; ++c)
      for (int64_t i = 0; i <= n; ++i) {
        V fi = e(NODE_MASS, i) * b_.a[GRAVITY][c];
        if (p_.has_node_forces) fi = fi + x_of(NODE_FORCES, c, i);
        f[c * (n + 1) + i] = fi;
      }
    if (p_.has_element_forces)
      for (int c = 0; c < 3; ++c)
        for (int64_t i = 0; i < n; ++i) {
          V half = T(0.5) * e3(ELEMENT_FORCES, c, n, i);
          f[c * (n + 1) + i] = f[c * (n + 1) + i] + half;
          f[c * (n + 1) + i + 1] = f[c * (n + 1) + i + 1] + half;
        }
    for (int64_t k = 0; k < 3 * n; ++k) tau[k] = splat<T>(0);
    // elastic.stretch_shear and elastic.rigid_body_couples, per element
    for (int64_t i = 0; i < n; ++i) {
      V3<V> t = {tan[i], tan[n + i], tan[2 * n + i]};
      V3<V> qt, stress;
      for (int a = 0; a < 3; ++a) qt[a] = q(a, 0, i) * t[0] + q(a, 1, i) * t[1] + q(a, 2, i) * t[2];
      for (int a = 0; a < 3; ++a) {
        V sigma = dil[i] * qt[a] - (a == 2 ? splat<T>(1) : splat<T>(0));
        stress[a] = e3(SHEAR, a, n, i) * (sigma - e3(REST_SIGMA, a, n, i));
      }
      V inv_dil = T(1) / dil[i];
      for (int c = 0; c < 3; ++c) {
        V world = (q(0, c, i) * stress[0] + q(1, c, i) * stress[1] + q(2, c, i) * stress[2]) * inv_dil;
        f[c * (n + 1) + i] = f[c * (n + 1) + i] + world;
        f[c * (n + 1) + i + 1] = f[c * (n + 1) + i + 1] - world;
      }
      V3<V> ts = cross(qt, stress);
      V3<V> om = {w(0, i), w(1, i), w(2, i)};
      V3<V> jw;
      for (int c = 0; c < 3; ++c) jw[c] = e3(INERTIA, c, n, i) * om[c] * inv_dil;
      V3<V> dv = {v(0, i + 1) - v(0, i), v(1, i + 1) - v(1, i), v(2, i + 1) - v(2, i)};
      V rate = dot(t, dv) / e(REST_LENGTHS, i) * inv_dil;
      V3<V> tr = cross(jw, om);
      for (int c = 0; c < 3; ++c) tau[c * n + i] = ts[c] * e(REST_LENGTHS, i) + tr[c] + jw[c] * rate;
    }
    // elastic.bend_twist, per interior node j between elements j and j+1
    for (int64_t j = 0; j + 1 < n; ++j) {
      V* qn[9];
      V* qp[9];
      q_ptrs(j + 1, qn);
      q_ptrs(j, qp);
      V3<V> phi = log_relative(s_, qn, qp);
      V inv_rvl = T(1) / e(REST_VORONOI, j);
      V3<V> kap, cpl;
      for (int c = 0; c < 3; ++c) {
        kap[c] = phi[c] * inv_rvl;
        cpl[c] = e3(BEND, c, n - 1, j) * (kap[c] - e3(REST_KAPPA, c, n - 1, j));
      }
      V vd = b_.vd[j];
      V inv_eps3 = T(1) / (vd * vd * vd);
      V3<V> kc = cross(kap, cpl);
      V avg = T(0.5) * e(REST_VORONOI, j) * inv_eps3;
      for (int c = 0; c < 3; ++c) {
        V d = cpl[c] * inv_eps3, a = kc[c] * avg;
        tau[c * n + j] = tau[c * n + j] + d + a;
        tau[c * n + j + 1] = tau[c * n + j + 1] - d + a;
      }
    }
    // held torques and couples (loads.external)
    if (p_.has_element_torques)
      for (int64_t i = 0; i < n; ++i)
        for (int a = 0; a < 3; ++a)
          tau[a * n + i] = tau[a * n + i] + q(a, 0, i) * e3(ELEMENT_TORQUES, 0, n, i) +
                           q(a, 1, i) * e3(ELEMENT_TORQUES, 1, n, i) +
                           q(a, 2, i) * e3(ELEMENT_TORQUES, 2, n, i);
    if (p_.has_element_couples)
      for (int64_t k = 0; k < 3 * n; ++k) tau[k] = tau[k] + b_.a[ELEMENT_COUPLES][k];
    // boundary.clamp_couple: the half element between the clamp and element 0's centre
    if (bs && !p_.rigid_clamp) {
      V* q0[9];
      V* qb[9];
      V dir[9];
      for (int i = 0; i < 9; ++i) {
        dir[i] = bs->dir[i];
        qb[i] = &dir[i];
      }
      q_ptrs(0, q0);
      V3<V> phi = log_relative(s_, q0, qb);
      V half = T(0.5) * e(REST_LENGTHS, 0);
      V3<V> kap, cpl;
      for (int c = 0; c < 3; ++c) {
        kap[c] = phi[c] / half;
        cpl[c] = e3(BEND, c, n - 1, 0) * (kap[c] - e3(REST_KAPPA, c, n - 1, 0));
      }
      V3<V> kc = cross(kap, cpl);
      for (int c = 0; c < 3; ++c) tau[c * n] = tau[c * n] - cpl[c] + T(0.5) * kc[c] * half;
    }
    contact(dt, want_info);
    // integrator.dynamic, integrator.damp, the clamp's rates
    for (int c = 0; c < 3; ++c)
      for (int64_t i = 0; i <= n; ++i)
        v(c, i) = (v(c, i) + dt * f[c * (n + 1) + i] / e(NODE_MASS, i)) * decay;
    for (int c = 0; c < 3; ++c)
      for (int64_t i = 0; i < n; ++i)
        w(c, i) = (w(c, i) + dt * dil[i] * tau[c * n + i] / e3(INERTIA, c, n, i)) * decay;
    if (bs) {
      for (int c = 0; c < 3; ++c) v(c, 0) = bs->vel[c];
      if (p_.rigid_clamp)
        for (int c = 0; c < 3; ++c) w(c, 0) = bs->om[c];
    }
  }

  // contact.plane_contact and contact.cylinder_contact, added to the node forces
  void contact(V dt, bool want_info) {
    const int64_t n = n_, kp = p_.d.k_plane, kc = p_.d.k_cyl;
    auto& f = b_.f;
    if (want_info) {
      for (auto& z : b_.cf) z = splat<T>(0);
      for (auto& z : b_.rf) z = splat<T>(0);
      for (auto& z : b_.rt) z = splat<T>(0);
    }
    if (kp == 0 && kc == 0) return;
    V k = b_.a[K_CONTACT][0], c = b_.a[C_CONTACT][0], fd = b_.a[FRICTION_DAMPING][0];
    V inv_dt = T(1) / dt;
    if (kp > 0) {
      for (int64_t i = 0; i <= n; ++i) {
        V r_lo = e(RADIUS, i > 0 ? i - 1 : 0), r_hi = e(RADIUS, i < n ? i : n - 1);
        V r = T(0.5) * (r_lo + r_hi);
        V wl = splat<T>(0);
        if (i < n) wl = wl + T(0.5) * e(REST_LENGTHS, i);
        if (i > 0) wl = T(0.5) * e(REST_LENGTHS, i - 1) + wl;
        V gamma = fd * e(NODE_MASS, i) * inv_dt;
        V3<V> xi = {x(0, i), x(1, i), x(2, i)}, vi = {v(0, i), v(1, i), v(2, i)};
        V3<V> total = {splat<T>(0), splat<T>(0), splat<T>(0)};
        for (int64_t j = 0; j < kp; ++j) {
          V3<V> nrm = {e3(PLANE_NORMAL, 0, kp, j), e3(PLANE_NORMAL, 1, kp, j), e3(PLANE_NORMAL, 2, kp, j)};
          V3<V> pt = {e3(PLANE_POINT, 0, kp, j), e3(PLANE_POINT, 1, kp, j), e3(PLANE_POINT, 2, kp, j)};
          V gap = dot(xi - pt, nrm) - r;
          V pen = vmax(-gap, splat<T>(0));
          V v_n = dot(vi, nrm);
          V f_n = normal_force<T>(pen, v_n, k * wl, c * wl);
          V3<V> fr = friction<T>(vi - v_n * nrm, f_n, e(PLANE_MU, j), gamma);
          V3<V> fj = f_n * nrm + fr;
          total = total + fj;
        }
        for (int cc = 0; cc < 3; ++cc) f[cc * (n + 1) + i] = f[cc * (n + 1) + i] + total[cc];
        if (want_info) {
          // contact._nodes_to_elements: share by the length each node stands for
          for (int cc = 0; cc < 3; ++cc) {
            V share = total[cc] / wl;
            if (i < n) b_.cf[cc * n + i] = b_.cf[cc * n + i] + share * (T(0.5) * e(REST_LENGTHS, i));
            if (i > 0) b_.cf[cc * n + i - 1] = b_.cf[cc * n + i - 1] + share * (T(0.5) * e(REST_LENGTHS, i - 1));
          }
        }
      }
    }
    for (int64_t j = 0; j < kc; ++j) {
      V3<V> ctr = {e3(CYL_CENTER, 0, kc, j), e3(CYL_CENTER, 1, kc, j), e3(CYL_CENTER, 2, kc, j)};
      V3<V> ax = {e3(CYL_AXIS, 0, kc, j), e3(CYL_AXIS, 1, kc, j), e3(CYL_AXIS, 2, kc, j)};
      V3<V> cv = {e3(CYL_VEL, 0, kc, j), e3(CYL_VEL, 1, kc, j), e3(CYL_VEL, 2, kc, j)};
      V3<V> cw = {e3(CYL_OMEGA, 0, kc, j), e3(CYL_OMEGA, 1, kc, j), e3(CYL_OMEGA, 2, kc, j)};
      V R = e(CYL_RADIUS, j), h = e(CYL_HALF, j), mu = e(CYL_MU, j);
      V reach = vsqrt<T>(R * R + h * h);  // the radius of the cylinder's bounding sphere
      V3<V> force_sum = {splat<T>(0), splat<T>(0), splat<T>(0)}, torque_sum = force_sum;
      for (int64_t i = 0; i < n; ++i) {
        V3<V> a = {x(0, i), x(1, i), x(2, i)}, b = {x(0, i + 1), x(1, i + 1), x(2, i + 1)};
        {
          // An element whose capsule lies outside the bounding sphere in every lane cannot
          // touch the cylinder: its penetration, hence its force, is exactly zero, so the
          // rest is skipped (most elements of a rod beside one object, every substep). A
          // point of the element is within len/2 of its midpoint; 1e-3 covers round-off.
          V3<V> off = splat<T>(T(0.5)) * (a + b) - ctr;
          V half_len = T(0.5) * b_.len[i];
          V lim = (reach + e(RADIUS, i) + half_len) * T(1.001);
          if (!any_lane(!(dot(off, off) > lim * lim))) continue;  // (NaN is near)
          // The same about the axis: a point of the element is at least the midpoint's
          // distance from the axis less len/2 from it; beyond the radius + the element's
          // radius there, in every lane, no penetration.
          V3<V> off_perp = off - dot(off, ax) * ax;
          V lim_r = (R + e(RADIUS, i) + half_len) * T(1.001);
          if (!any_lane(!(dot(off_perp, off_perp) > lim_r * lim_r))) continue;
        }
        // Clear of the cylinder's slab |z| <= h + radius at both ends, on the same side, in
        // every lane: the whole element is (its points' z lie between its ends'), so no
        // penetration; a margin of 1e-3 of the radius covers round-off (NaN is near).
        V3<V> r0 = a - ctr;
        const V slab = h + e(RADIUS, i) * T(1.001);
        {
          V z_a = dot(r0, ax), z_b = dot(b - ctr, ax);
          if (!any_lane(!(((z_a > slab) & (z_b > slab)) | ((z_a < -slab) & (z_b < -slab))))) continue;
        }
        V3<V> va = {v(0, i), v(1, i), v(2, i)}, vb = {v(0, i + 1), v(1, i + 1), v(2, i + 1)};
        // contact.closest_to_line
        V3<V> u = b - a;
        V3<V> u_perp = u - dot(u, ax) * ax, r_perp = r0 - dot(r0, ax) * ax;
        V uu = dot(u_perp, u_perp);
        auto parallel = uu <= T(1e-12) * dot(u, u);
        V s = -dot(r_perp, u_perp) / (parallel ? splat<T>(1) : uu);
        s = parallel ? splat<T>(0.5) : vmin(vmax(s, splat<T>(0)), splat<T>(1));
        V3<V> point = a + s * u;
        // contact.cylinder_distance
        V3<V> rel = point - ctr;
        V z = dot(rel, ax);
        V3<V> radial = rel - z * ax;
        V rho_sq = dot(radial, radial);
        {
          // the closest point beyond the radius + the element's radius from the axis, or
          // beyond the slab, in every lane (margins as above): the distance exceeds the
          // element's radius, the penetration is exactly zero (skips two square roots and
          // two divisions)
          V reach_r = (R + e(RADIUS, i)) * T(1.001);
          auto clear = (rho_sq > reach_r * reach_r) | ((z < T(0) ? -z : z) > slab);
          if (!any_lane(!clear)) continue;
        }
        auto rho_zero = rho_sq < T(1e-24);
        V rho = rho_zero ? splat<T>(0) : vsqrt<T>(rho_zero ? splat<T>(1) : rho_sq);
        V inv_rho = T(1) / (rho > T(0) ? rho : splat<T>(1));
        V3<V> n_r = inv_rho * radial;
        V sz = z > T(0) ? splat<T>(1) : (z < T(0) ? splat<T>(-1) : splat<T>(1));
        V3<V> n_z = sz * ax;
        V d_r = rho - R, d_z = (z < T(0) ? -z : z) - h;
        V out_r = vmax(d_r, splat<T>(0)), out_z = vmax(d_z, splat<T>(0));
        V out_sq = out_r * out_r + out_z * out_z;
        auto outside = out_sq > T(0);
        V out_dist = vsqrt<T>(outside ? out_sq : splat<T>(1));
        V inv_out = T(1) / out_dist;
        auto radial_face = d_r > d_z;
        V3<V> normal;
        for (int cc = 0; cc < 3; ++cc) {
          V n_out = (out_r * n_r[cc] + out_z * n_z[cc]) * inv_out;
          V n_in = radial_face ? n_r[cc] : n_z[cc];
          normal[cc] = outside ? n_out : n_in;
        }
        V dist = outside ? out_dist : vmax(d_r, d_z);
        V pen = vmax(e(RADIUS, i) - dist, splat<T>(0));
        if (!any_lane(pen != T(0))) continue;  // no lane penetrating: the force is exactly zero
        V3<V> sv = cv + cross(cw, rel);
        V3<V> v_rel = va + s * (vb - va) - sv;
        V v_n = dot(v_rel, normal);
        V rl = e(REST_LENGTHS, i);
        V f_n = normal_force<T>(pen, v_n, k * rl, c * rl);
        V gamma = fd * e(ELEMENT_MASS, i) * inv_dt;
        V3<V> fj = f_n * normal + friction<T>(v_rel - v_n * normal, f_n, mu, gamma);
        V one_minus = T(1) - s;
        for (int cc = 0; cc < 3; ++cc) {
          f[cc * (n + 1) + i] = f[cc * (n + 1) + i] + one_minus * fj[cc];
          f[cc * (n + 1) + i + 1] = f[cc * (n + 1) + i + 1] + s * fj[cc];
        }
        if (want_info) {
          for (int cc = 0; cc < 3; ++cc) b_.cf[cc * n + i] = b_.cf[cc * n + i] + fj[cc];
          force_sum = force_sum - fj;
          V3<V> arm = point - e(RADIUS, i) * normal - ctr;
          torque_sum = torque_sum - cross(arm, fj);
        }
      }
      if (want_info)
        for (int cc = 0; cc < 3; ++cc) {
          b_.rf[cc * kc + j] = force_sum[cc];
          b_.rt[cc * kc + j] = torque_sum[cc];
        }
    }
  }

  // step.advance: half drift, (kick, drift) n-1 times, kick, half drift
  void advance() {
    V dt = b_.a[DT][0];
    V half = T(0.5) * dt;
    V decay;  // integrator.damp's exact decay over dt, the same every substep
    for (int l = 0; l < W; ++l) decay[l] = std::exp(-b_.a[DAMPING][0][l] * dt[l]);
    const bool hb = p_.has_base;
    Base start{}, mid{};
    if (hb) {
      start = base_start();
      mid = start;
      advance_base(mid, half);
    }
    drift(half, hb ? &mid : nullptr);
    for (int64_t s = 0; s + 1 < p_.n_substeps; ++s) {
      kick(dt, decay, hb ? &mid : nullptr, false);
      if (hb) advance_base(mid, dt);
      drift(dt, hb ? &mid : nullptr);
    }
    kick(dt, decay, hb ? &mid : nullptr, true);
    Base end = start;
    if (hb) advance_base(end, T(p_.n_substeps) * dt);
    drift(half, hb ? &end : nullptr);
  }

 private:
  const Problem<T>& p_;
  Block<T>& b_;
  const Series<T>& s_;
  int64_t n_;
};

// run(first, last) over the blocks [0, blocks), split into contiguous ranges between `threads`
// threads (the caller's own included). Each block is computed alone, so the split does not
// change a bit of the result.
template <class Run>
void parallel_blocks(int64_t blocks, int64_t threads, Run run) {
  threads = std::max<int64_t>(1, std::min(threads, blocks));
  const int64_t per = (blocks + threads - 1) / threads;
  std::vector<std::thread> pool;
  for (int64_t t = 1; t < threads; ++t) {
    const int64_t a = t * per, b = std::min(blocks, a + per);
    if (a < b) pool.emplace_back([&run, a, b] { run(a, b); });
  }
  run(0, std::min(blocks, per));
  for (auto& th : pool) th.join();
}

}  // namespace jaxiil_native
