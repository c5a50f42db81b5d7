// Kajishima's volume-weighted direct forcing as an XLA FFI custom call (CPU): the forced predicted
// velocity u* + dt f and the particle loads, the same function as the reference
// (ibmdem_jax.ibm.native_forcing._reference: u_hat = u* - dt grad(p/rho), then
// ibmdem_jax.ibm.volume_fraction.component_boxes and ibmdem_jax.ibm.forcing.direct_forcing).
//
// Physics contract, per velocity component d at its faces: alpha_i = clip(1/2 - phi_i/(ramp h), 0, 1)
// from the true shape's signed distance phi_i (sphere or cylinder, shifted by the ramp's curvature
// bias) at the points of particle i's local box; A = sum_i alpha_i and B = sum_i alpha_i u_p,i on the
// grid (u_p = v + omega x r); the gas force f = s (B - A u_hat)/dt with s = 1/max(A, 1) or the
// time-consistent fraction beta(min(A,1))/A; the point forces s alpha_i (u_p,i - u_hat)/dt, summed
// per particle into F_i = -rho_f dV sum f_i and T_i = -rho_f dV sum r x f_i. The box geometry, the
// ramp, u_hat (the face pressure gradient with the solver's ghost values) and every sum over the
// grid follow the reference in order (A and B point by point, particle-major); the per-particle sums
// are plain sums (the reference's lever-arm reductions add in another order: equal to round-off).
//
// Cost: only where a particle is. A row of a box is evaluated only over the points inside the
// particle's reach (alpha > 0 needs |r| < bounding radius + ramp/2), branch-free so that it
// vectorizes; u_hat is formed only at the faces the particles touch; the output aliases u* (XLA
// passes the buffer through), so cells no particle touches cost nothing. The shape evaluation and
// the per-particle sums are spread over XLA's intra-op pool (particles of one run, or the members of
// a vmapped batch); the scatter of A and B stays serial, in the reference's order.
#include <cstdint>
#include <cstring>
#include <memory>
#include <vector>

#include "common.h"

#ifndef PROFILE_START   // phase timers for a profiling build (a harness defines them); no-ops here
#define PROFILE_START ((void)0);
#define PROFILE_LAP(k) ((void)0);
#define PROFILE_END ((void)0);
#endif

namespace {

using namespace ibmdem;

struct Config {
  int64_t shape[3];
  double origin[3], h;
  bool periodic[3], fixed_high[3];
  bool cylinder;
  double radius, half_length, width, shift, reach;
  int64_t box;
  bool relax;
  int sharpness;   // the forcing weight is 1 - (1 - alpha)^sharpness (1: Kajishima's alpha)
  double adaptive_re, retraction;   // adaptive_re > 0: the local sharpness of forcing.forcing_weight
  int ghost[3];          // the pressure's high-side ghost per axis: 0 Neumann (copy), 1 periodic, 2 p = 0 face
};

inline double component_offset(int d, int a) { return a == d ? 1.0 : 0.5; }

// sqrt with 0 at 0 (the reference's _safe_norm; its zero derivative is the reference's business)
template <typename T>
inline T safe_norm(T sq) { return std::sqrt(std::max(sq, T(0))); }

template <bool CYL, typename T>
inline T signed_distance(T radius, T half_length, T px, T py, T pz) {
  if (!CYL) return safe_norm(px * px + py * py + pz * pz) - radius;
  T d_r = safe_norm(px * px + py * py) - radius;
  T d_z = std::abs(pz) - half_length;
  T mr = std::max(d_r, T(0)), mz = std::max(d_z, T(0));
  T outside = safe_norm(mr * mr + mz * mz);
  return std::min(std::max(d_r, d_z), T(0)) + outside;
}

// alpha over n consecutive points of a row of the box (fixed i, j), blocks of 8 lanes with no branches
// so that the compiler vectorizes them (the arrays are padded to a multiple of 8 beyond n)
template <bool CYL, typename T>
void row_alpha(int64_t n, T ax, T ay, T az, const T* __restrict R, const T* __restrict rz, T radius, T half_length,
               T shift, T width, T* __restrict out) {
  const T r6 = R[6], r7 = R[7], r8 = R[8];
  for (int64_t k0 = 0; k0 < n; k0 += 8) {
#pragma GCC unroll 8
    for (int64_t l = 0; l < 8; ++l) {
      const int64_t k = k0 + l;
      T bx = ax + r6 * rz[k], by = ay + r7 * rz[k], bz = az + r8 * rz[k];   // R^T r
      T phi = signed_distance<CYL>(radius, half_length, bx, by, bz) + shift;
      out[k] = std::min(std::max(T(0.5) - phi / width, T(0)), T(1));
    }
  }
}

// the forcing weight 1 - (1 - alpha)^m of the sharpened forcing (forcing.direct_forcing), in place
template <typename T>
void sharpen(int64_t n, int m, T* __restrict out) {
  if (m <= 1) return;
  for (int64_t k = 0; k < n; ++k) {
    const T q = T(1) - out[k];
    T p = q;
    for (int j = 1; j < m; ++j) p *= q;
    out[k] = T(1) - p;
  }
}

template <typename T>
inline T rigid_component(int d, const T* v, const T* w, T rx, T ry, T rz) {
  if (d == 0) return v[0] + (w[1] * rz - w[2] * ry);
  if (d == 1) return v[1] + (w[2] * rx - w[0] * rz);
  return v[2] + (w[0] * ry - w[1] * rx);
}

// Branch-free exp and log for float (Cephes' expf/logf polynomials, within 2 ulp of the correctly
// rounded value, as XLA's own are): the compiler vectorizes loops that call them, which it cannot do
// with libm's. Double precision keeps libm.
inline float vexp(float x) {
  x = std::min(std::max(x, -87.3f), 88.3f);
  float n = std::floor(x * 1.44269504088896341f + 0.5f);
  float r = x - n * 0.693359375f - n * -2.12194440e-4f;
  float y = 1.9875691500E-4f;
  y = y * r + 1.3981999507E-3f;
  y = y * r + 8.3334519073E-3f;
  y = y * r + 4.1665795894E-2f;
  y = y * r + 1.6666665459E-1f;
  y = y * r + 5.0000001201E-1f;
  y = y * r * r + r + 1.0f;
  int32_t e = (int32_t(n) + 127) << 23;
  float scale;
  std::memcpy(&scale, &e, 4);
  return y * scale;
}

inline float vlog(float x) {   // x > 0 (normal)
  int32_t i;
  std::memcpy(&i, &x, 4);
  int32_t e = ((i >> 23) & 0xff) - 126;
  int32_t mi = (i & 0x007fffff) | 0x3f000000;      // mantissa in [0.5, 1)
  float m;
  std::memcpy(&m, &mi, 4);
  const bool small = m < 0.707106781186547524f;
  float f = small ? m + m - 1.0f : m - 1.0f;
  float ef = float(small ? e - 1 : e);
  float z = f * f;
  float y = 7.0376836292E-2f;
  y = y * f - 1.1514610310E-1f;
  y = y * f + 1.1676998740E-1f;
  y = y * f - 1.2420140846E-1f;
  y = y * f + 1.4249322787E-1f;
  y = y * f - 1.6668057665E-1f;
  y = y * f + 2.0000714765E-1f;
  y = y * f - 2.4999993993E-1f;
  y = y * f + 3.3333331174E-1f;
  y = y * f * z;
  y += -2.12194440e-4f * ef;
  y += -0.5f * z;
  return f + y + 0.693359375f * ef;
}

inline double vexp(double x) { return std::exp(x); }
inline double vlog(double x) { return std::log(x); }

// s with f_i = s alpha_i (u_p,i - u_hat)/dt (forcing.share_factor): 1/max(A, 1), or the
// time-consistent beta(min(A, 1))/A with beta = 1 - exp((dt/dt_ref) log(1 - a))
template <typename T>
inline T share_relax(T A, T ratio) {
  T a = std::min(std::max(A, T(0)), T(1) - T(1e-6));
  T beta = A >= T(1) - T(1e-6) ? T(1) : T(1) - vexp(ratio * vlog(T(1) - a));
  return beta / std::max(A, T(1e-12));
}

template <typename T>
inline T share(const Config& c, T A, T dt, T relax_dt) {
  return c.relax ? share_relax(A, dt / relax_dt) : T(1) / std::max(A, T(1));
}

// One particle's box for component d as rows: a row is a run of consecutive grid cells along z (the
// grid's fastest axis) at fixed (i, j), so every later pass over it is a contiguous, vectorizable
// loop. A row holds the points within the particle's reach; alpha may be 0 at its ends (a zero
// alpha adds nothing anywhere).
struct Row {
  int64_t g0;        // flat index of the row's first cell
  int32_t kd0;       // that cell's index along the component's own axis d
  int32_t n;         // cells in the row
  int32_t off;       // where its lanes start in the particle's lane arrays
};

template <typename T>
struct Box {
  std::vector<Row> rows;
  std::vector<T> rx, ry;          // per row
  std::vector<T> alpha, rz, up;   // per lane (padded by 8 after the last row): alpha, r_z, u_p
};

template <typename T>
void particle_rows(const Config& c, int d, const T* X, const T* Q, const T* V, const T* W, Box<T>& bx) {
  const int64_t b = c.box;
  bx.rows.clear();
  bx.rx.clear();
  bx.ry.clear();
  if (int64_t(bx.alpha.size()) < b * b * b + 8) {
    bx.alpha.resize(b * b * b + 8); bx.rz.resize(b * b * b + 8); bx.up.resize(b * b * b + 8);
  }
  const T h = T(c.h);
  int64_t kk[3][72];
  bool ok[3][72];
  T rel[3][72];
  for (int a = 0; a < 3; ++a) {
    const T off = T(component_offset(d, a));
    T xi = (X[a] - T(c.origin[a])) / h - off;
    int64_t k0 = int64_t(std::ceil(xi - T(c.reach)));
    const int64_t n = c.shape[a];
    const int64_t top = (component_offset(d, a) == 1.0 && c.fixed_high[a]) ? n - 1 : n;
    for (int64_t m = 0; m < b; ++m) {
      int64_t k = k0 + m;
      rel[a][m] = (T(c.origin[a]) + (T(k) + off) * h) - X[a];
      if (c.periodic[a]) {
        kk[a][m] = ((k % n) + n) % n;
        ok[a][m] = true;
      } else {
        kk[a][m] = k;
        ok[a][m] = k >= 0 && k < top;
      }
    }
  }
  int64_t zlo = 0, zhi = b;      // the lanes of a row inside the domain along z (all when periodic)
  while (zlo < b && !ok[2][zlo]) ++zlo;
  while (zhi > zlo && !ok[2][zhi - 1]) --zhi;
  T R[9];
  to_matrix(Q, R);
  const T width = T(c.width), shift = T(c.shift), radius = T(c.radius), half = T(c.half_length);
  // alpha > 0 needs phi < width/2, and phi >= |r| - bounding radius: only the points inside that
  // sphere (with a margin) are visited
  const double cut = c.reach * c.h * (1.0 + 1e-6) + std::abs(c.shift) + 1e-9 * c.h;
  const T cut2 = T(cut * cut);
  int32_t lanes = 0;
  T* __restrict al = bx.alpha.data();
  T* __restrict zz = bx.rz.data();
  for (int64_t i = 0; i < b; ++i) {
    if (!ok[0][i]) continue;
    const T rx = rel[0][i];
    for (int64_t j = 0; j < b; ++j) {
      if (!ok[1][j]) continue;
      const T ry = rel[1][j];
      const T rest = cut2 - (rx * rx + ry * ry);
      if (rest < T(0)) continue;
      const T zr = std::sqrt(rest);
      // the lanes with |r_z| <= zr (rel[2] rises by about h per lane), within the valid z range
      int64_t lo = std::max<int64_t>(zlo, int64_t(std::floor((-zr - rel[2][0]) / h)) - 1);
      int64_t hi = std::min<int64_t>(zhi, int64_t(std::ceil((zr - rel[2][0]) / h)) + 2);
      while (lo < hi && rel[2][lo] < -zr) ++lo;
      while (hi > lo && rel[2][hi - 1] > zr) --hi;
      if (lo >= hi) continue;
      const int64_t n = hi - lo;
      const T ax = R[0] * rx + R[3] * ry, ay = R[1] * rx + R[4] * ry, az = R[2] * rx + R[5] * ry;
      T* __restrict z = zz + lanes;
      for (int64_t m = 0; m < n; ++m) z[m] = rel[2][lo + m];
      for (int64_t m = n; m < ((n + 7) / 8) * 8; ++m) z[m] = T(0);
      if (c.cylinder) row_alpha<true>(n, ax, ay, az, R, z, radius, half, shift, width, al + lanes);
      else row_alpha<false>(n, ax, ay, az, R, z, radius, half, shift, width, al + lanes);
      if (c.adaptive_re <= 0) sharpen(n, c.sharpness, al + lanes);
      T* __restrict u = bx.up.data() + lanes;
      if (d == 0) for (int64_t m = 0; m < n; ++m) u[m] = V[0] + (W[1] * z[m] - W[2] * ry);
      else if (d == 1) for (int64_t m = 0; m < n; ++m) u[m] = V[1] + (W[2] * rx - W[0] * z[m]);
      else { const T u2 = V[2] + (W[0] * ry - W[1] * rx); for (int64_t m = 0; m < n; ++m) u[m] = u2; }
      const int64_t base = (kk[0][i] * c.shape[1] + kk[1][j]) * c.shape[2];
      const int32_t kd = int32_t(d == 0 ? kk[0][i] : kk[1][j]);
      auto add_row = [&](int64_t start, int64_t end) {
        bx.rows.push_back(Row{base + kk[2][start], d == 2 ? int32_t(kk[2][start]) : kd, int32_t(end - start),
                              lanes + int32_t(start - lo)});
        bx.rx.push_back(rx);
        bx.ry.push_back(ry);
      };
      if (!c.periodic[2]) {
        add_row(lo, hi);
      } else {     // a periodic z axis may wrap inside the row: runs of consecutive cells
        int64_t start = lo;
        for (int64_t k = lo + 1; k <= hi; ++k) {
          if (k < hi && kk[2][k] == kk[2][k - 1] + 1) continue;
          add_row(start, k);
          start = k;
        }
      }
      lanes += int32_t(hi - lo);
    }
  }
}


// Per-thread grid scratch. A cell's A, B (then s) and u_hat are valid for the current pass only
// when its stamp says so: stamp == 2 gen after the scatter of pass `gen`, 2 gen + 1 once finalized;
// anything older reads as zero. So nothing is cleared between passes.
template <typename T>
struct Scratch {
  std::vector<T> A, B, U, phi;   // phi = p / rho with one padding cell
  std::vector<uint32_t> stamp;
  uint32_t gen = 0;
  uint32_t next_pass(int64_t cells) {
    if (int64_t(stamp.size()) != cells || gen >= 0x7FFFFFF0u) { stamp.assign(cells, 0); gen = 0; }
    A.resize(cells); B.resize(cells); U.resize(cells); phi.resize(cells + 1);
    return ++gen;
  }
};

// phi at the high-side neighbour (along d) of the row's cells: a pointer into the grid unless the row
// reaches the last layer along d, where the solver's ghost goes into buf
template <typename T>
const T* neighbour_phi(const Config& c, int d, const Row& row, int64_t stride, const T* phi, T* buf) {
  const int64_t nd = c.shape[d], g0 = row.g0, n = row.n, k0 = row.kd0;
  const bool edge = d == 2 ? k0 + n >= nd : k0 + 1 >= nd;
  if (!edge) return phi + g0 + stride;
  const int ghost_kind = c.ghost[d];
  for (int64_t m = 0; m < n; ++m) {
    const int64_t k = d == 2 ? k0 + m : k0, g = g0 + m;
    if (k + 1 < nd) buf[m] = phi[g + stride];
    else buf[m] = ghost_kind == 1 ? phi[g - k * stride] : (ghost_kind == 2 ? -phi[g] : phi[g]);
  }
  return buf;
}

// The adaptive forcing weight in place of alpha for the rows of particle bx in the slab [g_lo, g_hi)
// (forcing.forcing_weight): m = 1 + (M - 1) / (1 + Re / Re_c), Re = |u_hat - u_p| h / nu, the ramp
// shifted inward by retraction (m - 1) / ((M - 1) ramp), weight 1 - (1 - alpha)^m
template <typename T>
void adaptive_weights(const Config& c, int d, Box<T>& bx, int64_t g_lo, int64_t g_hi, int64_t stride,
                      const T* ud, const T* phi, T dt, T nu) {
  const T h = T(c.h), M = T(c.sharpness), rc = T(c.adaptive_re);
  const T shift_scale = T(c.retraction) / ((M - T(1)) * T(c.width / c.h));
  T buf[72];
  for (const Row& row : bx.rows) {
    if (row.g0 < g_lo || row.g0 >= g_hi) continue;
    const T* __restrict q = neighbour_phi(c, d, row, stride, phi, buf);
    const T* __restrict ph = phi + row.g0;
    const T* __restrict us = ud + row.g0;
    const T* __restrict up = bx.up.data() + row.off;
    T* __restrict al = bx.alpha.data() + row.off;
    for (int32_t m = 0; m < row.n; ++m) {
      const T uh = us[m] - dt * ((q[m] - ph[m]) / h);
      const T re = std::abs(uh - up[m]) * (h / nu);
      const T mm = T(1) + (M - T(1)) / (T(1) + re / rc);
      const T a = al[m];
      T sh = std::min(std::max(a - shift_scale * (mm - T(1)), T(0)), T(1));
      if (a >= T(1)) sh = T(1);
      al[m] = sh < T(1) ? T(1) - vexp(mm * vlog(T(1) - sh)) : T(1);
    }
  }
}

// For the rows of particle bx in the slab [g_lo, g_hi): u_hat = u* - dt grad(p/rho), s, f and the
// forced velocity of every cell not finalized yet (another particle's row may have done some), and
// the particle's loads from these rows (its point forces f_p summed with their lever arms). The
// high-side neighbour of a face is phi[g + stride] inside the grid and the solver's ghost on its
// last layer (projection.gradient_centre_to_face). `od` is the output and may be u* itself.
template <typename T>
void finalize_particle(const Config& c, int d, const Box<T>& bx, int64_t g_lo, int64_t g_hi, int64_t stride,
                       const T* ud, const T* phi, T dt, T relax_dt, T* __restrict A, const T* __restrict Bs,
                       T* __restrict U, uint32_t* __restrict stamp, uint32_t gen, T* od, T out[4]) {
  const uint32_t scattered = 2 * gen, finalized = 2 * gen + 1;
  const T h = T(c.h), ratio = c.relax ? dt / relax_dt : T(0);
  const bool relax = c.relax;
  T Fi = 0, tx = 0, ty = 0, tz = 0;
  T buf[72], nw[72], shv[72];
  for (size_t r = 0; r < bx.rows.size(); ++r) {
    const Row& row = bx.rows[r];
    if (row.g0 < g_lo || row.g0 >= g_hi) continue;
    const int64_t g0 = row.g0, n = row.n;
    const T* nx = neighbour_phi(c, d, row, stride, phi, buf);
    uint32_t* __restrict st = stamp + g0;
    T* __restrict a = A + g0;
    T* __restrict uu = U + g0;
    const T* __restrict bb = Bs + g0;
    const T* __restrict ph = phi + g0;
    const T* __restrict us = ud + g0;
    const T* __restrict q = nx;
    bool fresh = true;
    for (int64_t m = 0; m < n; ++m) fresh &= st[m] == scattered;
    if (fresh) {                      // no cell of the row finalized by another particle's row
      if (relax) for (int64_t m = 0; m < n; ++m) shv[m] = share_relax(a[m], ratio);
      else for (int64_t m = 0; m < n; ++m) shv[m] = T(1) / std::max(a[m], T(1));
      for (int64_t m = 0; m < n; ++m) {
        T grad = (q[m] - ph[m]) / h;
        T uh = us[m] - dt * grad;
        T f = (shv[m] * (bb[m] - a[m] * uh)) / dt;
        nw[m] = us[m] + dt * f;
        a[m] = shv[m];
        uu[m] = uh;
        st[m] = finalized;
      }
      std::copy(nw, nw + n, od + g0);
    } else {
      for (int64_t m = 0; m < n; ++m) {
        if (st[m] != scattered) continue;
        T grad = (q[m] - ph[m]) / h;
        T uh = us[m] - dt * grad;
        T sh = relax ? share_relax(a[m], ratio) : T(1) / std::max(a[m], T(1));
        T f = (sh * (bb[m] - a[m] * uh)) / dt;
        od[g0 + m] = us[m] + dt * f;
        a[m] = sh;
        uu[m] = uh;
        st[m] = finalized;
      }
    }
    const T* __restrict al = bx.alpha.data() + row.off;
    const T* __restrict up = bx.up.data() + row.off;
    const T* __restrict zz = bx.rz.data() + row.off;
    T sf = 0, sfz = 0;
    for (int64_t m = 0; m < n; ++m) {
      T fp = ((a[m] * al[m]) * (up[m] - uu[m])) / dt;
      sf += fp;
      sfz += zz[m] * fp;
    }
    const T rx = bx.rx[r], ry = bx.ry[r];
    Fi += sf;
    if (d == 0) { ty += sfz; tz -= ry * sf; }          // r x (f e_d)
    else if (d == 1) { tx -= sfz; tz += rx * sf; }
    else { tx += ry * sf; ty -= rx * sf; }
  }
  out[0] = Fi; out[1] = tx; out[2] = ty; out[3] = tz;
}

template <typename T, typename Par>
void member(Par&& parallel, const Config& c, int64_t N, const T* ustar, const T* p, const T* X, const T* Q,
            const T* V, const T* W, const T* prm, T* out, T* F, T* Tq, int64_t threads) {
  const int64_t cells = c.shape[0] * c.shape[1] * c.shape[2];
  const T dt = prm[0], rho = prm[1], relax_dt = prm[2], nu = prm[3];
  const T scale = -rho * T(c.h * c.h * c.h);
  if (out != ustar) std::copy(ustar, ustar + 3 * cells, out);
  std::fill(F, F + 3 * N, T(0));
  std::fill(Tq, Tq + 3 * N, T(0));
  thread_local Scratch<T> scratch;
  thread_local std::vector<Box<T>> boxes;
  thread_local std::vector<T> partial;      // per owner and particle: F_d and the three torque parts
  if (int64_t(boxes.size()) < N) boxes.resize(N);
  Scratch<T>& s = scratch;                   // (a lambda on a pool thread names its own thread_locals)
  std::vector<Box<T>>& bxs = boxes;
  auto each = [&](int64_t n, auto&& fn) {
    if (threads > 1) parallel(n, fn);
    else for (int64_t i = 0; i < n; ++i) fn(i);
  };
  // the grid is split into `owners` slabs of x-planes, each owned by one thread: a row lies in one
  // plane, and a cell's contributions still arrive in particle order, so the sums are the serial ones
  const int64_t owners = std::max<int64_t>(threads, 1);
  const int64_t plane = c.shape[1] * c.shape[2];
  const int64_t slab = ((c.shape[0] + owners - 1) / owners) * plane;
  partial.assign(owners * N * 4, T(0));
  T* __restrict part = partial.data();
  PROFILE_START
  for (int d = 0; d < 3; ++d) {
    const uint32_t gen = s.next_pass(cells);
    T* __restrict A = s.A.data();
    T* __restrict Bs = s.B.data();
    T* __restrict U = s.U.data();
    T* __restrict phi = s.phi.data();
    uint32_t* __restrict stamp = s.stamp.data();
    if (d == 0) {
      for (int64_t g = 0; g < cells; ++g) phi[g] = p[g] / rho;    // the reference's p / rho
      phi[cells] = T(0);
    }
    const T* ud = ustar + d * cells;
    T* od = out + d * cells;
    const int64_t stride = d == 0 ? plane : (d == 1 ? c.shape[2] : 1);
    each(N, [&](int64_t i) { particle_rows(c, d, X + 3 * i, Q + 4 * i, V + 3 * i, W + 3 * i, bxs[i]); });
    PROFILE_LAP(0)
    each(owners, [&](int64_t t) {
      const int64_t g0 = t * slab, g1 = std::min(cells, g0 + slab);
      const uint32_t scattered = 2 * gen;
      if (c.adaptive_re > 0)   // each owner rewrites the lanes of its own rows only
        for (int64_t i = 0; i < N; ++i) adaptive_weights(c, d, bxs[i], g0, g1, stride, ud, phi, dt, nu);
      // A and B, cell by cell in the reference's order (particle-major); a stale cell starts at 0
      for (int64_t i = 0; i < N; ++i) {
        const Box<T>& bx = bxs[i];
        for (const Row& row : bx.rows) {
          if (row.g0 < g0 || row.g0 >= g1) continue;
          const T* __restrict al = bx.alpha.data() + row.off;
          const T* __restrict up = bx.up.data() + row.off;
          T* __restrict a = A + row.g0;
          T* __restrict bb = Bs + row.g0;
          uint32_t* __restrict st = stamp + row.g0;
          for (int32_t m = 0; m < row.n; ++m) {
            const bool live = st[m] == scattered;
            a[m] = (live ? a[m] : T(0)) + al[m];
            bb[m] = (live ? bb[m] : T(0)) + al[m] * up[m];
            st[m] = scattered;
          }
        }
      }
      // the forced velocity once per touched cell, and the point forces of the slab's rows
      T* __restrict pt = part + t * N * 4;
      for (int64_t i = 0; i < N; ++i)
        finalize_particle(c, d, bxs[i], g0, g1, stride, ud, phi, dt, relax_dt, A, Bs, U, stamp, gen, od, pt + 4 * i);
    });
    PROFILE_LAP(1)
    for (int64_t i = 0; i < N; ++i) {
      T Fi = 0, tx = 0, ty = 0, tz = 0;
      for (int64_t t = 0; t < owners; ++t) {
        const T* pt = part + (t * N + i) * 4;
        Fi += pt[0]; tx += pt[1]; ty += pt[2]; tz += pt[3];
      }
      F[3 * i + d] += scale * Fi;
      Tq[3 * i] += scale * tx;
      Tq[3 * i + 1] += scale * ty;
      Tq[3 * i + 2] += scale * tz;
    }
    PROFILE_LAP(2)
  }
  PROFILE_END
}

// inputs: 0 u* (3, nx, ny, nz), 1 p (nx, ny, nz), 2 position (N, 3), 3 orientation (N, 4), 4 velocity,
// 5 omega (N, 3), 6 (dt, rho_f, relax_dt, nu); outputs: 0 u* + dt f (may alias input 0), 1 F, 2 T (N, 3)
template <typename T>
ffi::Error forward_typed(ffi::ThreadPool& pool, const Config& c, const ffi::RemainingArgs& args,
                         ffi::RemainingRets& rets) {
  auto dx = args.get<ffi::AnyBuffer>(2).value().dimensions();
  const int64_t cells = c.shape[0] * c.shape[1] * c.shape[2];
  const int64_t N = dx[dx.size() - 2];
  int64_t B = 1;
  for (size_t a = 0; a + 2 < dx.size(); ++a) B *= dx[a];
  auto fin = [&](size_t k) { return args.get<ffi::AnyBuffer>(k).value().template typed_data<T>(); };
  auto fout = [&](size_t k) { return rets.get<ffi::AnyBuffer>(k).value()->template typed_data<T>(); };
  const T *us = fin(0), *p = fin(1), *X = fin(2), *Q = fin(3), *V = fin(4), *W = fin(5), *prm = fin(6);
  T *u = fout(0), *F = fout(1), *Tq = fout(2);
  auto par = [&](int64_t n, auto&& fn) { parallel_members(pool, n, fn); };
  if (B == 1) {
    member<T>(par, c, N, us, p, X, Q, V, W, prm, u, F, Tq, N > 1 ? pool.num_threads() : 1);
  } else {
    parallel_members(pool, B, [&](int64_t b) {
      member<T>(par, c, N, us + 3 * cells * b, p + cells * b, X + 3 * N * b, Q + 4 * N * b, V + 3 * N * b,
                W + 3 * N * b, prm + 4 * b, u + 3 * cells * b, F + 3 * N * b, Tq + 3 * N * b, 1);
    });
  }
  return ffi::Error::Success();
}

ffi::Error IbmForward(ffi::ThreadPool pool, ffi::RemainingArgs args, ffi::RemainingRets rets,
                      ffi::Span<const int64_t> shape, ffi::Span<const double> origin, double h,
                      ffi::Span<const int64_t> periodic, ffi::Span<const int64_t> fixed_high,
                      ffi::Span<const int64_t> ghost, int64_t cylinder, double radius, double half_length,
                      double width, double shift, double reach, int64_t box, int64_t relax,
                      int64_t sharpness, double adaptive_re, double retraction) {
  Config c;
  for (int a = 0; a < 3; ++a) {
    c.shape[a] = shape[a];
    c.origin[a] = origin[a];
    c.periodic[a] = periodic[a] != 0;
    c.fixed_high[a] = fixed_high[a] != 0;
    c.ghost[a] = int(ghost[a]);
  }
  c.h = h;
  c.cylinder = cylinder != 0;
  c.radius = radius;
  c.half_length = half_length;
  c.width = width;
  c.shift = shift;
  c.reach = reach;
  c.box = box;
  c.relax = relax != 0;
  c.sharpness = int(sharpness);
  c.adaptive_re = adaptive_re;
  c.retraction = retraction;
  if (box > 64) return ffi::Error::InvalidArgument("ibm_forcing: local box above 64 points per axis");
  auto dtype = args.get<ffi::AnyBuffer>(2).value().element_type();
  if (dtype == ffi::DataType::F32) return forward_typed<float>(pool, c, args, rets);
  if (dtype == ffi::DataType::F64) return forward_typed<double>(pool, c, args, rets);
  return ffi::Error::InvalidArgument("ibm_forcing: float32 or float64 only");
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(IbmdemIbmForcingFwd, IbmForward,
                              ffi::Ffi::Bind()
                                  .Ctx<ffi::ThreadPool>()
                                  .RemainingArgs()
                                  .RemainingRets()
                                  .Attr<ffi::Span<const int64_t>>("shape")
                                  .Attr<ffi::Span<const double>>("origin")
                                  .Attr<double>("h")
                                  .Attr<ffi::Span<const int64_t>>("periodic")
                                  .Attr<ffi::Span<const int64_t>>("fixed_high")
                                  .Attr<ffi::Span<const int64_t>>("ghost")
                                  .Attr<int64_t>("cylinder")
                                  .Attr<double>("radius")
                                  .Attr<double>("half_length")
                                  .Attr<double>("width")
                                  .Attr<double>("shift")
                                  .Attr<double>("reach")
                                  .Attr<int64_t>("box")
                                  .Attr<int64_t>("relax")
                                  .Attr<int64_t>("sharpness")
                                  .Attr<double>("adaptive_re")
                                  .Attr<double>("retraction"));
