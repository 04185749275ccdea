// One chunk of the blind-grasp env's physics (jaxiil/arm/env.py: `rod.advance_coupled` with
// the hooks of `BlindGraspEnv._coupling`) as one fused CPU kernel, called from JAX through the
// XLA FFI (jaxiil/arm/native/__init__.py builds and registers it).
//
// The rod's substep is rod_kernel.h's (the same code as the bare rod's kernel); this file adds
// the env's side, term for term as the JAX functions each block names, in the JAX code's
// order of operations, so that float64 agrees with it to round-off:
//
//   start:  PID output for the first substep (base.pid_step), the clamp's midpoint pose,
//           half drift; couple
//   couple: servos (tendons.servo_step) -> both tendons' tensions, channel state
//           (friction_direction, holding_tension) and loads (tendons.drive) and the ground's push (contact.plane_contact, a node load),
//           on the rod's midpoint configuration -> the object at its midpoint pose
//           (objects.half_kinematic) and its parts as the rod's cylinders
//           (objects.world_cylinders)
//   kick:   the rod's (elastic, gravity, loads, object contact, damping, clamp rates)
//   react:  the object's wrench from the rod's reactions and the ground (objects.arm_wrench,
//           ground_wrench), its velocity (objects.dynamic) and pose (half_kinematic), the
//           running sums (env._Acc), the clamp's pose at the substep's end, the PID for the
//           next substep; then a full drift (or the closing half drift)
//
// As in advance.cc, a block of W environments (one per SIMD lane) is copied into local memory
// once, all the chunk's substeps run on it there, and blocks are shared between threads. The
// final re-orthonormalisation of the directors, the time and the blow-up test run in JAX.
//
// Buffers, all of one float type and batch-minor (environments last, B of them), in the
// order jaxiil/arm/native/__init__.py::_ARGS lists (`EArg` here); results: the carried state
// (`EArg` 0 .. N_STATE-1) after the chunk.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "rod_kernel.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

using namespace jaxiil_native;

// argument indices (keep in step with _ARGS in __init__.py)
enum EArg {
  // carried state (also the results, in this order)
  S_X, S_V, S_Q, S_OMEGA,                   // rod (3, n+1), (3, n+1), (3, 3, n), (3, n)
  S_BASE_POS, S_BASE_VEL, S_BASE_INT, S_BASE_TARGET,  // base and PID, (3,) each
  S_SPOOL, S_TENSION,                       // (2,) each
  S_SIGMA, S_SLIDE, S_HOLD,                 // the channel (tendons.ChannelState): (2, n), (2, n), (2,)
  S_OBJ_POS, S_OBJ_ROT, S_OBJ_VEL, S_OBJ_OMEGA,  // (3,), (3, 3), (3,), (3,)
  S_V_SUM, S_V_SQ, S_F_SUM, S_F_MAX,        // (3,), (), (n,), (n,)
  N_STATE,
  // the rod's parameters
  P_REST_LENGTHS = N_STATE, P_REST_VORONOI, P_RADIUS, P_ELEMENT_MASS, P_NODE_MASS, P_INERTIA,
  P_SHEAR, P_BEND, P_REST_SIGMA, P_REST_KAPPA, P_DAMPING, P_GRAVITY,
  // tendons and servos
  T_OFFSETS,        // (2, 3, n)
  T_ANCHORS,        // (2, 3)
  T_REST_LENGTH, T_FRICTION, T_SPOOL_TARGET,  // (2,) each
  T_FRICTION_LENGTH, T_SPOOL_STEP, T_STIFFNESS, T_STALL,  // () each; spool step = speed * dt
  // the base
  B_KP, B_KI, B_KD, B_DIRECTORS,  // (), (), (), (3, 3)
  // contact: the rod's penalty constants, the ground plane
  C_K, C_C, C_FD, G_POINT, G_NORMAL, G_MU,  // (), (), (), (3,), (3,), ()
  // the object
  O_PART_OFFSET, O_PART_AXIS, O_PART_RADIUS, O_PART_HALF,  // (3, k), (3, k), (k,), (k,)
  O_MASS, O_INERTIA, O_INERTIA_INV, O_FRICTION, O_GRAVITY,  // (), (3, 3), (3, 3), (), (3,)
  O_RIM,                                   // (3, m)
  O_GROUND_K, O_GROUND_C, O_GROUND_GAMMA, O_GROUND_MU,  // () each (objects.ground_wrench)
  N_EARGS
};
static_assert(N_STATE == 21 && N_EARGS == 66, "argument list");

struct EDims {
  int64_t n, B, k, m;
};

int64_t erows(int arg, const EDims& d) {
  const int64_t n = d.n, k = d.k, m = d.m;
  switch (arg) {
    case S_X: case S_V: return 3 * (n + 1);
    case S_Q: return 9 * n;
    case S_OMEGA: return 3 * n;
    case S_BASE_POS: case S_BASE_VEL: case S_BASE_INT: case S_BASE_TARGET: return 3;
    case S_SPOOL: case S_TENSION: case S_HOLD: return 2;
    case S_SIGMA: case S_SLIDE: return 2 * n;
    case S_OBJ_POS: case S_OBJ_VEL: case S_OBJ_OMEGA: return 3;
    case S_OBJ_ROT: return 9;
    case S_V_SUM: return 3;
    case S_V_SQ: return 1;
    case S_F_SUM: case S_F_MAX: return n;
    case P_REST_LENGTHS: case P_RADIUS: case P_ELEMENT_MASS: return n;
    case P_REST_VORONOI: return n - 1;
    case P_NODE_MASS: return n + 1;
    case P_INERTIA: case P_SHEAR: case P_REST_SIGMA: return 3 * n;
    case P_BEND: case P_REST_KAPPA: return 3 * (n - 1);
    case P_DAMPING: return 1;
    case P_GRAVITY: return 3;
    case T_OFFSETS: return 6 * n;
    case T_ANCHORS: return 6;
    case T_REST_LENGTH: case T_FRICTION: case T_SPOOL_TARGET: return 2;
    case T_FRICTION_LENGTH: case T_SPOOL_STEP: case T_STIFFNESS: case T_STALL: return 1;
    case B_KP: case B_KI: case B_KD: return 1;
    case B_DIRECTORS: return 9;
    case C_K: case C_C: case C_FD: case G_MU: return 1;
    case G_POINT: case G_NORMAL: return 3;
    case O_PART_OFFSET: case O_PART_AXIS: return 3 * k;
    case O_PART_RADIUS: case O_PART_HALF: return k;
    case O_MASS: case O_FRICTION: return 1;
    case O_INERTIA: case O_INERTIA_INV: return 9;
    case O_GRAVITY: return 3;
    case O_RIM: return 3 * m;
    case O_GROUND_K: case O_GROUND_C: case O_GROUND_GAMMA: case O_GROUND_MU: return 1;
    default: return 0;
  }
}

// the rod's argument each of the env's rod buffers fills
constexpr std::pair<int, Arg> kRodSlots[] = {
    {S_X, X}, {S_V, VEL}, {S_Q, Q}, {S_OMEGA, OMEGA},
    {P_REST_LENGTHS, REST_LENGTHS}, {P_REST_VORONOI, REST_VORONOI}, {P_RADIUS, RADIUS},
    {P_ELEMENT_MASS, ELEMENT_MASS}, {P_NODE_MASS, NODE_MASS}, {P_INERTIA, INERTIA},
    {P_SHEAR, SHEAR}, {P_BEND, BEND}, {P_REST_SIGMA, REST_SIGMA}, {P_REST_KAPPA, REST_KAPPA},
    {P_DAMPING, DAMPING}, {P_GRAVITY, GRAVITY}, {C_K, K_CONTACT}, {C_C, C_CONTACT},
    {C_FD, FRICTION_DAMPING},
};

template <class T>
struct EnvProblem {
  EDims d;
  const T* in[N_EARGS];
  T* out[N_STATE];
  int64_t n_substeps;
  double dt;
};

// jnp.maximum and jnp.minimum (NaN in either argument gives NaN)
template <class V>
inline V vmax_nan(V a, V b) {
  V r = a > b ? a : b;
  r = b != b ? b : r;
  return a != a ? a : r;
}

template <class V>
inline V vmin_nan(V a, V b) {
  V r = a < b ? a : b;
  r = b != b ? b : r;
  return a != a ? a : r;
}

template <class T>
class Chunk {
 public:
  using V = typename Lanes<T>::V;
  static constexpr int W = Lanes<T>::W;
  using Base = typename Rod<T>::Base;

  // base.BaseState, one per lane
  struct Pid {
    V3<V> pos, vel, integ, target;
  };

  Chunk(const EnvProblem<T>& p, const Series<T>& s) : p_(p), s_(s), n_(p.d.n), k_(p.d.k), m_(p.d.m) {
    const int64_t n = n_;
    rp_.d = {n, p.d.B, k_, 0};
    rp_.n_substeps = p.n_substeps;
    rp_.rigid_clamp = false;  // advance_coupled's default, as the env calls it
    rp_.has_base = true;
    rp_.has_node_forces = rp_.has_element_forces = rp_.has_element_torques = true;
    rp_.has_element_couples = false;
    rb_.f.resize(3 * (n + 1));
    rb_.tau.resize(3 * n);
    rb_.cf.resize(3 * n);
    rb_.rf.resize(3 * k_);
    rb_.rt.resize(3 * k_);
    rb_.len.resize(n);
    rb_.dil.resize(n);
    rb_.tan.resize(3 * n);
    rb_.vd.resize(std::max<int64_t>(n - 1, 1));
    rb_.a[NODE_FORCES].resize(3 * (n + 1));
    rb_.a[ELEMENT_FORCES].resize(3 * n);
    rb_.a[ELEMENT_TORQUES].resize(3 * n);
    rb_.a[CYL_CENTER].resize(3 * k_);
    rb_.a[CYL_AXIS].resize(3 * k_);
    rb_.a[CYL_VEL].resize(3 * k_);
    rb_.a[CYL_OMEGA].resize(3 * k_);
    rb_.a[CYL_MU].resize(k_);
    arm_.resize(6 * n);
    seg_.resize(6 * n);
    before_.resize(2 * n);
    lever_.resize(3 * k_);
    for (auto* g : {&g_r_, &g_kw_, &g_cw_, &g_gamma_}) g->resize(n + 1);
  }

  void run_block(int64_t b0, int64_t nb) {
    const EDims& d = p_.d;
    for (int a = 0; a < N_EARGS; ++a) e_[a] = Block<T>::load(p_.in[a], erows(a, d), d.B, b0, nb);
    for (const auto& [mine, rods] : kRodSlots) rb_.a[rods] = e_[mine];
    rb_.a[CYL_RADIUS] = e_[O_PART_RADIUS];
    rb_.a[CYL_HALF] = e_[O_PART_HALF];
    for (int64_t j = 0; j < k_; ++j) rb_.a[CYL_MU][j] = e_[O_FRICTION][0];  // env._cylinders
    for (int64_t r = 0; r < 9; ++r) dirs_[r] = e_[B_DIRECTORS][r];
    ground_constants();
    advance();
    for (int i = 0; i < 4; ++i) e_[kRodSlots[i].first] = rb_.a[kRodSlots[i].second];  // the rod
    for (int a = 0; a < N_STATE; ++a) Block<T>::store(e_[a], p_.out[a], d.B, b0, nb);
  }

 private:
  V& e(int arg, int64_t r) { return e_[arg][r]; }
  V3<V> e3(int arg) { return {e_[arg][0], e_[arg][1], e_[arg][2]}; }
  void set3(int arg, const V3<V>& v) {
    for (int c = 0; c < 3; ++c) e_[arg][c] = v[c];
  }
  V splatT(double x) { return splat<T>(T(x)); }

  // base.pid_step: acceleration from the controller, then velocity, then position
  Pid pid_step(const Pid& b) {
    const V dt = splatT(p_.dt);
    Pid o = b;
    for (int c = 0; c < 3; ++c) {
      V error = b.target[c] - b.pos[c];
      o.integ[c] = b.integ[c] + error * dt;
      V accel = e(B_KI, 0) * o.integ[c] - e(B_KP, 0) * b.pos[c] - e(B_KD, 0) * b.vel[c];
      o.vel[c] = b.vel[c] + accel * dt;
      o.pos[c] = b.pos[c] + o.vel[c] * dt;
    }
    return o;
  }

  // A clamp pose that does not turn, its directors the base's: the poses below only move
  // it (set_pose), so the directors are copied once a block, not at every substep
  Base still_pose() {
    Base bs;
    bs.om = {splat<T>(0), splat<T>(0), splat<T>(0)};
    for (int r = 0; r < 9; ++r) bs.dir[r] = dirs_[r];
    return bs;
  }
  // _coupling.pose_at: the clamp at `position`, moving at `velocity`, not turning
  static void set_pose(Base& bs, const V3<V>& position, const V3<V>& velocity) {
    bs.pos = position;
    bs.vel = velocity;
  }
  // _coupling.pose_mid
  void pose_mid(Base& bs, const Pid& old_b, const Pid& new_b) {
    const V half = splatT(0.5 * p_.dt);
    set_pose(bs, old_b.pos + half * new_b.vel, new_b.vel);
  }

  // objects.half_kinematic: pose advanced by half_dt at the current velocities
  void object_half_kinematic() {
    const V half = splatT(0.5 * p_.dt);
    V3<V> w = e3(S_OBJ_OMEGA), vel = e3(S_OBJ_VEL), pos = e3(S_OBJ_POS);
    set3(S_OBJ_POS, pos + half * vel);
    V* rot[9];
    for (int r = 0; r < 9; ++r) rot[r] = &e_[S_OBJ_ROT][r];
    // rotate() applies exp(-[theta]x): the turn exp([omega half]x) is theta = -(omega half)
    V3<V> th = half * w;
    rotate(s_, rot, V3<V>{-th[0], -th[1], -th[2]});
  }

  // objects._mv(R, v[:, j]) for the object's rotation
  V3<V> rot_mv(int arg, int64_t j, int64_t cols) {
    const auto& R = e_[S_OBJ_ROT];
    V3<V> out;
    for (int c = 0; c < 3; ++c)
      out[c] = R[c * 3 + 0] * e(arg, 0 * cols + j) + R[c * 3 + 1] * e(arg, 1 * cols + j) +
               R[c * 3 + 2] * e(arg, 2 * cols + j);
    return out;
  }

  // objects.world_cylinders and env._cylinders: the parts in the world, as the rod's cylinders
  void cylinders() {
    V3<V> pos = e3(S_OBJ_POS), vel = e3(S_OBJ_VEL), w = e3(S_OBJ_OMEGA);
    const int64_t k = k_;
    for (int64_t j = 0; j < k; ++j) {
      V3<V> lever = rot_mv(O_PART_OFFSET, j, k);
      V3<V> axis = rot_mv(O_PART_AXIS, j, k);
      V3<V> sv = vel + cross(w, lever);
      for (int c = 0; c < 3; ++c) {
        lever_[c * k + j] = lever[c];
        rb_.a[CYL_CENTER][c * k + j] = pos[c] + lever[c];
        rb_.a[CYL_AXIS][c * k + j] = axis[c];
        rb_.a[CYL_OMEGA][c * k + j] = w[c];
        rb_.a[CYL_VEL][c * k + j] = sv[c];
      }
    }
  }

  // tendons.drive: both tendons' tensions, and the sum of their loads on the elements.
  // Two passes over the elements, both tendons in each (the rod's directors and positions
  // are read once for the two, and a block's arrays outgrow the L1 cache, so loads count):
  // the paths (each segment's direction; the lengths, which set the tensions), then each
  // element's load from the tension entering and leaving it, pull_{i+1} - pull_i.
  void tendon_loads(const Base& pose) {
    const int64_t n = n_;
    const V* x = rb_.a[X].data();
    const V* q = rb_.a[Q].data();
    V* F = rb_.a[ELEMENT_FORCES].data();
    V* M = rb_.a[ELEMENT_TORQUES].data();
    const V* off = e_[T_OFFSETS].data();
    const auto& anc = e_[T_ANCHORS];
    V* arm = arm_.data();  // (2, 3, n): p_j - c_j per tendon
    V* dir = seg_.data();  // (2, 3, n): the segments' unit vectors per tendon
    V* before = before_.data();  // (2, n): the path length before each segment
    const T eps2 = T(1e-12);  // tendons._TURN_EPS2
    const T eps = std::sqrt(eps2);
    V3<V> prev[2];
    V length[2];
    for (int k = 0; k < 2; ++k) {
      // the spool's exit: base + Q_base^T r_anchor
      for (int c = 0; c < 3; ++c)
        prev[k][c] = pose.pos[c] + (dirs_[0 * 3 + c] * anc[k * 3 + 0] + dirs_[1 * 3 + c] * anc[k * 3 + 1] +
                                    dirs_[2 * 3 + c] * anc[k * 3 + 2]);
      length[k] = splat<T>(0);
    }
    V3<V> x_lo = {x[0], x[n + 1], x[2 * (n + 1)]};
    for (int64_t i = 0; i < n; ++i) {
      V3<V> x_hi = {x[i + 1], x[(n + 1) + i + 1], x[2 * (n + 1) + i + 1]};
      V3<V> centre;
      for (int c = 0; c < 3; ++c) centre[c] = T(0.5) * (x_hi[c] + x_lo[c]);
      x_lo = x_hi;
      V qi[9];
      for (int r = 0; r < 9; ++r) qi[r] = q[r * n + i];
      for (int k = 0; k < 2; ++k) {
        V3<V> point, sq;
        for (int c = 0; c < 3; ++c) {
          // p_j - c_j = Q_j^T r_j
          V a = qi[0 * 3 + c] * off[(k * 3 + 0) * n + i] + qi[1 * 3 + c] * off[(k * 3 + 1) * n + i] +
                qi[2 * 3 + c] * off[(k * 3 + 2) * n + i];
          arm[(k * 3 + c) * n + i] = a;
          point[c] = centre[c] + a;
          sq[c] = point[c] - prev[k][c];
        }
        V l, inv_len;
        norm_and_inverse<T>(dot(sq, sq), l, inv_len);
        for (int c = 0; c < 3; ++c) dir[(k * 3 + c) * n + i] = sq[c] * inv_len;
        before[k * n + i] = length[k];  // the path length before segment i
        length[k] = length[k] + l;
        prev[k] = point;
      }
    }
    V tension[2], mu[2], hold[2];
    bool frictionless[2];
    for (int k = 0; k < 2; ++k) {
      // tendons.tension: elastic, capped at the servo's stall tension (inf: no limit)
      V stiff = e(T_STIFFNESS, 0);
      V elastic = stiff * vmax(length[k] - e(T_REST_LENGTH, k) + e(S_SPOOL, k), splat<T>(0));
      tension[k] = vmin_nan(elastic, e(T_STALL, 0));
      e(S_TENSION, k) = tension[k];
      mu[k] = e(T_FRICTION, k);
      frictionless[k] = !any_lane(mu[k] != T(0));
      // tendons._slide: where the tendon's material stands at each segment's start, and the
      // directions its sliding there gives (friction_direction)
      V stretch = tension[k] / (stiff > T(0) ? stiff : splat<T>(1));
      V taut_spool = e(T_REST_LENGTH, k) - length[k] + stretch;
      V spool_eff = elastic > T(0) ? taut_spool : e(S_SPOOL, k);
      V keep = T(1) - stretch / length[k];
      for (int64_t i = 0; i < n; ++i) {
        V slide = spool_eff + before[k * n + i] * keep;
        V sigma = e(S_SIGMA, k * n + i) + (slide - e(S_SLIDE, k * n + i)) / e(T_FRICTION_LENGTH, 0);
        e(S_SIGMA, k * n + i) = vmin(vmax(sigma, splat<T>(-1)), splat<T>(1));
        e(S_SLIDE, k * n + i) = slide;
      }
      // tendons.holding_tension: sliding in at the servo end (sigma_0 = +1) the hold restarts
      V floor = e(S_SIGMA, k * n) >= T(1) ? splat<T>(0) : e(S_HOLD, k);
      hold[k] = vmax_nan(floor, tension[k]);
      e(S_HOLD, k) = hold[k];
    }
    const V3<V> none = {splat<T>(0), splat<T>(0), splat<T>(0)};
    V3<V> u_prev[2] = {none, none}, pull_prev[2] = {none, none};
    V rate_sum[2] = {splat<T>(0), splat<T>(0)};  // sum_{i<=j} mu sigma_i dtheta_i
    for (int64_t i = 0; i <= n; ++i) {
      V3<V> f_sum, tq_sum;
      for (int k = 0; k < 2; ++k) {
        V3<V> pull = none;  // past the tip: nothing leaves
        if (i < n) {
          V3<V> u = {dir[(k * 3 + 0) * n + i], dir[(k * 3 + 1) * n + i], dir[(k * 3 + 2) * n + i]};
          V t_seg = tension[k];
          if (!frictionless[k]) {
            // tendons.segment_turns: the chord turning where segment i begins
            if (i > 0) {
              V3<V> du = u - u_prev[k];
              V turn = vsqrt<T>(du[0] * du[0] + du[1] * du[1] + du[2] * du[2] + eps2) - eps;
              rate_sum[k] = rate_sum[k] + mu[k] * e(S_SIGMA, k * n + i) * turn;
            }
            V arg = -rate_sum[k];
            V decay;
            for (int l = 0; l < W; ++l) decay[l] = std::exp(arg[l]);
            t_seg = vmin(tension[k] * decay, hold[k]);  // friction holds tension, never makes it
          }
          pull = t_seg * u;
          u_prev[k] = u;
        }
        if (i > 0) {
          // element i-1: pulled by the segment leaving it, less the one entering it; the
          // loads sum as 0 + first tendon's + second's (the first sum is the load itself)
          const int64_t j = i - 1;
          V3<V> f = pull - pull_prev[k];
          V3<V> tq = cross(V3<V>{arm[(k * 3 + 0) * n + j], arm[(k * 3 + 1) * n + j], arm[(k * 3 + 2) * n + j]}, f);
          f_sum = k == 0 ? f : f_sum + f;
          tq_sum = k == 0 ? tq : tq_sum + tq;
        }
        pull_prev[k] = pull;
      }
      if (i > 0)
        for (int c = 0; c < 3; ++c) {
          F[c * n + i - 1] = f_sum[c];
          M[c * n + i - 1] = tq_sum[c];
        }
    }
  }

  // contact.plane_contact's per-node constants for the ground (the same expressions, once a
  // chunk instead of every substep): the node's radius, stiffness and damping scaled by the
  // length it stands for, and its friction slope
  void ground_constants() {
    const int64_t n = n_;
    const auto& rl = e_[P_REST_LENGTHS];
    const auto& rad = e_[P_RADIUS];
    V k = e(C_K, 0), c = e(C_C, 0), fd = e(C_FD, 0);
    V dt = splatT(p_.dt);
    for (int64_t i = 0; i <= n; ++i) {
      V r = T(0.5) * (rad[i > 0 ? i - 1 : 0] + rad[i < n ? i : n - 1]);
      V h_hi = i < n ? T(0.5) * rl[i] : splat<T>(0);
      V h_lo = i > 0 ? T(0.5) * rl[i - 1] : splat<T>(0);
      V w = h_hi + h_lo;
      g_r_[i] = r;
      g_kw_[i] = k * w;
      g_cw_[i] = c * w;
      g_gamma_[i] = fd * e(P_NODE_MASS, i) / dt;
    }
  }

  // contact.plane_contact with the ground, passed to the rod as node forces. Nodes above the
  // ground in every lane get exactly zero force; where that is every node the rod is told
  // there are no node forces this substep (adding zeros changes nothing).
  void ground_push() {
    const int64_t n = n_;
    auto& x = rb_.a[X];
    auto& v = rb_.a[VEL];
    auto& out = rb_.a[NODE_FORCES];
    V mu = e(G_MU, 0);
    V3<V> nrm = e3(G_NORMAL), pt = e3(G_POINT);
    bool any = false;
    for (int64_t i = 0; i <= n; ++i) {
      V3<V> xi = {x[i], x[(n + 1) + i], x[2 * (n + 1) + i]};
      V gap = dot(xi - pt, nrm) - g_r_[i];
      V pen = vmax(-gap, splat<T>(0));
      if (!any_lane(pen != T(0))) {  // no lane penetrating: the force is exactly zero
        if (any)
          for (int cc = 0; cc < 3; ++cc) out[cc * (n + 1) + i] = splat<T>(0);
        continue;
      }
      if (!any) {  // the nodes before this one: zero
        for (int cc = 0; cc < 3; ++cc)
          for (int64_t j = 0; j < i; ++j) out[cc * (n + 1) + j] = splat<T>(0);
        any = true;
      }
      V3<V> vi = {v[i], v[(n + 1) + i], v[2 * (n + 1) + i]};
      V v_n = dot(vi, nrm);
      V f_n = normal_force<T>(pen, v_n, g_kw_[i], g_cw_[i]);
      V3<V> fr = friction<T>(vi - v_n * nrm, f_n, mu, g_gamma_[i]);
      for (int cc = 0; cc < 3; ++cc) out[cc * (n + 1) + i] = f_n * nrm[cc] + fr[cc];
    }
    rp_.has_node_forces = any;
  }

  // _coupling.couple: servos, tendon loads and the ground on the midpoint rod, the object
  void couple(const Base& pose) {
    for (int k = 0; k < 2; ++k) {
      V old = e(S_SPOOL, k), step = e(T_SPOOL_STEP, 0);
      V spool = old + vmin(vmax(e(T_SPOOL_TARGET, k) - old, -step), step);
      e(S_SPOOL, k) = spool;
    }
    tendon_loads(pose);
    ground_push();
    object_half_kinematic();
    cylinders();
  }

  // objects.ground_wrench: the ground's force and torque on the object at its midpoint pose
  void ground_wrench(V3<V>& force, V3<V>& torque) {
    V3<V> pos = e3(S_OBJ_POS), vel = e3(S_OBJ_VEL), w = e3(S_OBJ_OMEGA);
    V k = e(O_GROUND_K, 0), c = e(O_GROUND_C, 0), gamma = e(O_GROUND_GAMMA, 0);
    V gmu = e(O_GROUND_MU, 0);
    const V zero = splat<T>(0);
    force = {zero, zero, zero};
    torque = force;
    for (int64_t j = 0; j < m_; ++j) {
      const auto& R = e_[S_OBJ_ROT];
      V lever_z = R[6] * e(O_RIM, j) + R[7] * e(O_RIM, m_ + j) + R[8] * e(O_RIM, 2 * m_ + j);
      V z = pos[2] + lever_z - T(0);
      V pen = vmax(-z, zero);
      if (!any_lane(pen != T(0))) continue;  // no lane below the ground: zero force
      V3<V> lever = rot_mv(O_RIM, j, m_);
      V3<V> vp = vel + cross(w, lever);
      V f_n = pen > T(0) ? vmax(k * pen - c * vp[2], zero) : zero;
      V3<V> v_t = {vp[0], vp[1], zero};
      V sq = dot(v_t, v_t);
      auto is_zero = sq < T(1e-24);
      V root, inv_root;  // (float64: sqrt and 1 / sqrt exactly, as the JAX code)
      norm_and_inverse<T>(is_zero ? splat<T>(1) : sq, root, inv_root);
      V speed = is_zero ? zero : root;
      V mag = vmin(gmu * f_n, gamma * speed);
      V inv = is_zero ? splat<T>(1) : inv_root;  // 1 / (speed > 0 ? speed : 1)
      V3<V> f = {-mag * v_t[0] * inv, -mag * v_t[1] * inv, -mag * v_t[2] * inv + f_n};
      force = force + f;
      torque = torque + cross(lever, f);
    }
  }

  // objects.dynamic: velocity update from the total wrench (Euler's equations)
  void object_dynamic(const V3<V>& force, const V3<V>& torque) {
    const auto& R = e_[S_OBJ_ROT];
    auto mv = [&](const std::vector<V>& m, const V3<V>& a) {
      V3<V> o;
      for (int i = 0; i < 3; ++i) o[i] = m[i * 3 + 0] * a[0] + m[i * 3 + 1] * a[1] + m[i * 3 + 2] * a[2];
      return o;
    };
    auto mtv = [&](const std::vector<V>& m, const V3<V>& a) {
      V3<V> o;
      for (int j = 0; j < 3; ++j) o[j] = m[0 * 3 + j] * a[0] + m[1 * 3 + j] * a[1] + m[2 * 3 + j] * a[2];
      return o;
    };
    V3<V> w = e3(S_OBJ_OMEGA), vel = e3(S_OBJ_VEL);
    V3<V> momentum = mv(R, mv(e_[O_INERTIA], mtv(R, w)));
    V3<V> rate = mv(R, mv(e_[O_INERTIA_INV], mtv(R, torque - cross(w, momentum))));
    V dt = splatT(p_.dt), mass = e(O_MASS, 0);
    V3<V> g = e3(O_GRAVITY);
    for (int c = 0; c < 3; ++c) {
      vel[c] = vel[c] + dt * (force[c] / mass + g[c]);
      w[c] = w[c] + dt * rate[c];
    }
    set3(S_OBJ_VEL, vel);
    set3(S_OBJ_OMEGA, w);
  }

  // _coupling.react: the object, the running sums, the clamp's end pose, the next PID output
  void react(Pid& base, Pid& base_next, Base& pose_next, Base& pose_end) {
    const int64_t n = n_, k = k_;
    // objects.arm_wrench (lever: the parts' offsets at the midpoint pose, from `cylinders`)
    V3<V> f_arm = {splat<T>(0), splat<T>(0), splat<T>(0)}, t_arm = f_arm;
    for (int64_t j = 0; j < k; ++j) {
      V3<V> rf = {rb_.rf[j], rb_.rf[k + j], rb_.rf[2 * k + j]};
      V3<V> rt = {rb_.rt[j], rb_.rt[k + j], rb_.rt[2 * k + j]};
      V3<V> lever = {lever_[j], lever_[k + j], lever_[2 * k + j]};
      t_arm = t_arm + (rt + cross(lever, rf));
      f_arm = f_arm + rf;
    }
    V3<V> f_gr, t_gr;
    ground_wrench(f_gr, t_gr);
    object_dynamic(f_arm + f_gr, t_arm + t_gr);
    object_half_kinematic();
    // the running sums (env._Acc): the tip's velocity relative to the base, the object's
    // contact force on each element
    const Pid& b_new = base_next;
    auto& v = rb_.a[VEL];
    V3<V> v_rel;
    for (int c = 0; c < 3; ++c) v_rel[c] = v[c * (n + 1) + n] - b_new.vel[c];
    for (int c = 0; c < 3; ++c) e(S_V_SUM, c) = e(S_V_SUM, c) + v_rel[c];
    e(S_V_SQ, 0) = e(S_V_SQ, 0) + dot(v_rel, v_rel);
    for (int64_t i = 0; i < n; ++i) {
      V3<V> cf = {rb_.cf[i], rb_.cf[n + i], rb_.cf[2 * n + i]};
      V sq = dot(cf, cf);
      auto is_zero = sq < T(1e-24);  // rm.safe_norm
      // untouched in every lane: f = 0 adds nothing to the sum and the (non-negative) max
      if (!any_lane(!is_zero)) continue;
      V f = is_zero ? splat<T>(0) : vsqrt<T>(is_zero ? splat<T>(1) : sq);
      e(S_F_SUM, i) = e(S_F_SUM, i) + f;
      e(S_F_MAX, i) = vmax_nan(e(S_F_MAX, i), f);
    }
    const V dt = splatT(p_.dt);
    set_pose(pose_end, base.pos + dt * b_new.vel, b_new.vel);
    Pid after = pid_step(b_new);
    base = b_new;
    base_next = after;
    pose_mid(pose_next, base, base_next);
  }

  // rod.advance_coupled: half drift, (couple, kick, react, drift) n times, the last drift half
  void advance() {
    Rod<T> rod(rp_, rb_, s_);
    const V dt = splatT(p_.dt), half = splatT(0.5 * p_.dt);
    V decay;  // integrator.damp's exact decay over dt
    for (int l = 0; l < W; ++l) decay[l] = std::exp(-e(P_DAMPING, 0)[l] * dt[l]);
    Pid base{e3(S_BASE_POS), e3(S_BASE_VEL), e3(S_BASE_INT), e3(S_BASE_TARGET)};
    Pid base_next = pid_step(base);
    Base pose = still_pose(), pose_next = pose, pose_end = pose;
    pose_mid(pose, base, base_next);
    rod.drift(half, &pose);
    couple(pose);
    for (int64_t s = 0; s < p_.n_substeps; ++s) {
      rod.kick(dt, decay, &pose, true);
      react(base, base_next, pose_next, pose_end);
      if (s + 1 < p_.n_substeps) {
        rod.drift(dt, &pose_next);
        set_pose(pose, pose_next.pos, pose_next.vel);
        couple(pose);
      }
    }
    rod.drift(half, &pose_end);
    set3(S_BASE_POS, base.pos);
    set3(S_BASE_VEL, base.vel);
    set3(S_BASE_INT, base.integ);
    set3(S_BASE_TARGET, base.target);
  }

  const EnvProblem<T>& p_;
  const Series<T>& s_;
  const int64_t n_, k_, m_;
  Problem<T> rp_;
  Block<T> rb_;
  std::vector<V> e_[N_EARGS];
  V dirs_[9];
  std::vector<V> arm_, seg_, lever_, before_;
  std::vector<V> g_r_, g_kw_, g_cw_, g_gamma_;  // ground_constants
};

template <class T>
void run_blocks(const EnvProblem<T>& p, int64_t first, int64_t last) {
  constexpr int W = Lanes<T>::W;
  static const Series<T> series;
  Chunk<T> chunk(p, series);
  for (int64_t block = first; block < last; ++block) {
    const int64_t b0 = block * W;
    chunk.run_block(b0, std::min<int64_t>(W, p.d.B - b0));
  }
}

template <class T>
ffi::Error run(const EnvProblem<T>& p, int64_t threads) {
  const int64_t blocks = (p.d.B + Lanes<T>::W - 1) / Lanes<T>::W;
  parallel_blocks(blocks, threads, [&p](int64_t a, int64_t b) { run_blocks(p, a, b); });
  return ffi::Error::Success();
}

template <class T>
ffi::Error chunk_impl(ffi::RemainingArgs args, ffi::RemainingRets rets, int64_t n_substeps,
                      double dt, int64_t threads) {
  if (args.size() != N_EARGS || rets.size() != N_STATE)
    return ffi::Error::InvalidArgument("jaxiil arm chunk: expected 66 arguments and 21 results");
  if (n_substeps < 1) return ffi::Error::InvalidArgument("jaxiil arm chunk: n_substeps < 1");
  EnvProblem<T> p;
  for (int i = 0; i < N_EARGS; ++i) {
    auto buf = args.get<ffi::AnyBuffer>(i);
    if (buf.has_error()) return buf.error();
    p.in[i] = static_cast<const T*>(buf->untyped_data());
    auto dims = buf->dimensions();
    if (i == S_X) {
      if (dims.size() != 3) return ffi::Error::InvalidArgument("x must be (3, n+1, B)");
      p.d.n = dims[1] - 1;
      p.d.B = dims[2];
    }
    if (i == O_PART_RADIUS) p.d.k = dims[0];
    if (i == O_RIM) p.d.m = dims[1];
  }
  for (int i = 0; i < N_STATE; ++i) {
    auto buf = rets.get<ffi::AnyBuffer>(i);
    if (buf.has_error()) return buf.error();
    p.out[i] = static_cast<T*>((*buf)->untyped_data());
  }
  if (p.d.n < 2) return ffi::Error::InvalidArgument("a rod needs at least 2 elements");
  p.n_substeps = n_substeps;
  p.dt = dt;
  return run(p, threads);
}

}  // namespace

#define JAXIIL_ARM_BIND                  \
  ffi::Ffi::Bind()                       \
      .RemainingArgs()                   \
      .RemainingRets()                   \
      .Attr<int64_t>("n_substeps")       \
      .Attr<double>("dt")                \
      .Attr<int64_t>("threads")

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxiilArmChunkF32, chunk_impl<float>, JAXIIL_ARM_BIND);
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxiilArmChunkF64, chunk_impl<double>, JAXIIL_ARM_BIND);
