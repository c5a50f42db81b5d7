// The multi-sphere DEM contact loads as XLA FFI custom calls (CPU): forward and its exact adjoint.
//
// Physics contract: the same function as ibmdem_jax.dem.model._loads (the pure-JAX reference),
// term by term and in the same summation order: sphere frame x_k = X_b + R(q_b) off_s; per sphere
// pair slot the linear spring-dashpot with tangential history of ibmdem_jax.dem.contact
// (shared damping, the contact-window weight phi, Coulomb cap, spring rotated into the tangent
// plane); per (sphere, wall) slot the same law with the wall's mu and the body mass; loads summed
// per body as the reference's scatter-adds do (pair slots on body i, then their negatives on body
// j, then wall slots, each in slot order). The adjoint (`dem_contact_bwd`) is the hand-written
// reverse mode of that function: given the output cotangents it returns the cotangents of every
// floating-point input (body poses and velocities, the histories and the seven parameters),
// tested against jax.vjp of the reference in float64.
//
// Batching: every buffer may carry leading member axes (jax.ffi vmap_method="broadcast_all"); the
// members are independent and run on XLA's intra-op thread pool.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <memory>
#include <mutex>
#include <condition_variable>
#include <vector>

#include "common.h"

namespace {

using namespace ibmdem;


// ---- static configuration (FFI attributes) -----------------------------------------------------
struct Config {
  int64_t S = 1;                       // spheres per body
  std::vector<double> offsets;         // (S, 3) body frame
  std::vector<double> radii;           // (S,)
  std::vector<double> wall_points;     // (W, 3)
  std::vector<double> wall_normals;    // (W, 3)
  double period[3] = {0, 0, 0};
  bool periodic = false;
  bool uniform = true;
  bool shared_damping = true;
  bool clip_tension = false;
  double max_overlap = 1.0;
  double volume = 0.0;
};

enum Param { P_DT = 0, P_DENSITY, P_KN, P_KT, P_E, P_MUPP, P_MUPW, N_PARAMS };


// γ(e) = a/sqrt(1+a²), a = -ln(clip(e, 1e-12, 1))/π, and dγ/de
template <typename T>
inline T damping_ratio(T e, T* dgde) {
  T ec = std::min(std::max(e, T(1e-12)), T(1));
  T a = -std::log(ec) / T(M_PI);
  T s = std::sqrt(T(1) + a * a);
  if (dgde) {
    T dclip = (e > T(1e-12) && e < T(1)) ? T(1) : ((e == T(1) || e == T(1e-12)) ? T(0.5) : T(0));
    *dgde = dclip * (T(1) / (s * s * s)) * (-T(1) / (T(M_PI) * ec));
  }
  return a / s;
}


// ---- the contact law of one slot (ibmdem_jax.dem.contact.spring_dashpot) ------------------------
template <typename T>
struct Law {
  // inputs
  T ov; V<T> n, vrel, vdisp, sh; T meff, share, kn, kt, gamma, mu, dt; bool valid; bool clip;
  // intermediates
  T vn, etan, etat, window, p0, phi, fnraw, fnmag, fnpos, vdn, old_, new_, rf, shn, ftm, cap, sc, ftnm, scn;
  V<T> vt, vdt, pr, rot, xi, ft0, ft, ftn0, ftn;
  bool active, moving, near, slip, slipn;
  // outputs
  V<T> force, xi_out;

  void forward() {
    vn = dot(vrel, n);
    vt = vrel - n * vn;
    share = std::max(share, T(1));
    etan = T(2) * gamma * std::sqrt(meff * kn / share);
    etat = T(2) * gamma * std::sqrt(meff * kt / share);
    active = valid && ov > T(0);
    window = std::abs(vn) * dt;
    moving = window > T(1e-12);
    if (moving) {
      p0 = ov / window + T(0.5);
      phi = std::min(std::max(p0, T(0)), T(1));
    } else {
      p0 = T(0);
      phi = ov > T(0) ? T(1) : T(0);
    }
    near = valid && phi > T(0);
    fnraw = kn * std::max(ov, T(0)) + phi * etan * vn;
    fnpos = std::max(fnraw, T(0));
    fnmag = clip ? fnpos : fnraw;
    V<T> fn = n * (-fnmag);
    vdn = dot(vdisp, n);
    vdt = vdisp - n * vdn;
    old_ = norm(sh);
    shn = dot(sh, n);
    pr = sh - n * shn;
    new_ = norm(pr);
    rf = new_ > T(0) ? old_ / new_ : T(0);
    rot = pr * rf;
    xi = rot + vdt * dt;
    ft0 = xi * (-kt) - vt * etat;
    ftm = norm(ft0);
    cap = mu * fnpos;
    slip = ftm > cap;
    sc = slip ? cap / ftm : T(1);
    ft = ft0 * sc;
    V<T> xi2 = slip ? (ft + vt * etat) * (T(-1) / kt) : xi;
    ftn0 = vt * (-phi * etat);
    ftnm = norm(ftn0);
    slipn = ftnm > cap;
    scn = slipn ? cap / ftnm : T(1);
    ftn = ftn0 * scn;
    V<T> zero{0, 0, 0};
    force = active ? fn + ft : (near ? fn + ftn : zero);
    xi_out = active ? xi2 : zero;
  }

  // cotangents of the inputs from those of (force, xi_out); accumulates into the g_* members
  T g_ov = 0, g_meff = 0, g_kn = 0, g_kt = 0, g_gamma = 0, g_mu = 0, g_dt = 0;
  V<T> g_n{0, 0, 0}, g_vrel{0, 0, 0}, g_vdisp{0, 0, 0}, g_sh{0, 0, 0};

  void backward(V<T> G, V<T> H) {
    V<T> zero{0, 0, 0};
    if (!active && !near) return;
    V<T> g_fn = G, g_ft = active ? G : zero, g_ftn = active ? zero : G, g_xi2 = active ? H : zero;
    T g_fnmag = -dot(n, g_fn);
    g_n = g_n + g_fn * (-fnmag);
    T g_fnpos = 0, g_fnraw = 0, g_phi = 0, g_etan = 0, g_etat = 0, g_vn = 0, g_cap = 0;
    V<T> g_vt = zero, g_xi = zero;
    if (clip) g_fnpos += g_fnmag; else g_fnraw += g_fnmag;
    if (active) {
      // xi2
      if (slip) {
        T c = T(-1) / kt;
        V<T> u = ft + vt * etat;
        g_ft = g_ft + g_xi2 * c;
        g_vt = g_vt + g_xi2 * (c * etat);
        g_etat += c * dot(vt, g_xi2);
        g_kt += dot(u, g_xi2) / (kt * kt);
      } else {
        g_xi = g_xi + g_xi2;
      }
      // ft = ft0 * sc
      V<T> g_ft0 = g_ft * sc;
      if (slip) {
        T g_sc = dot(ft0, g_ft);
        g_cap += g_sc / ftm;
        T g_ftm = -g_sc * cap / (ftm * ftm);
        g_ft0 = g_ft0 + ft0 * (g_ftm / ftm);
      }
      // ft0 = xi*(-kt) - vt*etat
      g_xi = g_xi + g_ft0 * (-kt);
      g_kt += -dot(xi, g_ft0);
      g_vt = g_vt - g_ft0 * etat;
      g_etat += -dot(vt, g_ft0);
      // xi = rot + vdt*dt
      V<T> g_rot = g_xi;
      V<T> g_vdt = g_xi * dt;
      g_dt += dot(vdt, g_xi);
      // vdt = vdisp - n*vdn, vdn = vdisp.n
      g_vdisp = g_vdisp + g_vdt;
      g_n = g_n + g_vdt * (-vdn);
      T g_vdn = -dot(n, g_vdt);
      g_vdisp = g_vdisp + n * g_vdn;
      g_n = g_n + vdisp * g_vdn;
      // rot = pr * rf
      V<T> g_pr = g_rot * rf;
      if (new_ > T(0)) {
        T g_rf = dot(pr, g_rot);
        T g_old = g_rf / new_;
        T g_new = -g_rf * old_ / (new_ * new_);
        if (old_ > T(0)) g_sh = g_sh + sh * (g_old / old_);
        g_pr = g_pr + pr * (g_new / new_);
      }
      // pr = sh - n*shn, shn = sh.n
      g_sh = g_sh + g_pr;
      g_n = g_n + g_pr * (-shn);
      T g_shn = -dot(n, g_pr);
      g_sh = g_sh + n * g_shn;
      g_n = g_n + sh * g_shn;
    } else {
      // ftn = ftn0 * scn, ftn0 = vt * (-phi*etat)
      V<T> g_ftn0 = g_ftn * scn;
      if (slipn) {
        T g_scn = dot(ftn0, g_ftn);
        g_cap += g_scn / ftnm;
        T g_ftnm = -g_scn * cap / (ftnm * ftnm);
        g_ftn0 = g_ftn0 + ftn0 * (g_ftnm / ftnm);
      }
      g_vt = g_vt + g_ftn0 * (-phi * etat);
      T vg = dot(vt, g_ftn0);
      g_phi += -etat * vg;
      g_etat += -phi * vg;
    }
    // cap = mu * fnpos
    g_mu += fnpos * g_cap;
    g_fnpos += mu * g_cap;
    if (fnraw > T(0)) g_fnraw += g_fnpos;
    else if (fnraw == T(0)) g_fnraw += T(0.5) * g_fnpos;
    // fnraw = kn*max(ov,0) + phi*etan*vn
    T ovp = std::max(ov, T(0));
    g_kn += ovp * g_fnraw;
    if (ov > T(0)) g_ov += kn * g_fnraw;
    g_phi += etan * vn * g_fnraw;
    g_etan += phi * vn * g_fnraw;
    g_vn += phi * etan * g_fnraw;
    // phi
    // phi = clip(p0, 0, 1) = min(max(p0, 0), 1): JAX gives a tie half the cotangent
    T dphi = (p0 > T(0) && p0 < T(1)) ? T(1) : ((p0 == T(0) || p0 == T(1)) ? T(0.5) : T(0));
    if (moving && dphi > T(0)) {
      T g_p0 = g_phi * dphi;
      g_ov += g_p0 / window;
      T g_window = -g_p0 * ov / (window * window);
      T sgn = vn > T(0) ? T(1) : (vn < T(0) ? T(-1) : T(0));
      g_vn += sgn * dt * g_window;
      g_dt += std::abs(vn) * g_window;
    }
    // etan, etat = 2 gamma sqrt(meff k / share)
    {
      T sn = std::sqrt(meff * kn / share), st = std::sqrt(meff * kt / share);
      g_gamma += T(2) * sn * g_etan + T(2) * st * g_etat;
      if (sn > T(0)) {
        T gi = T(2) * gamma * g_etan / (T(2) * sn) / share;
        g_meff += kn * gi;
        g_kn += meff * gi;
      }
      if (st > T(0)) {
        T gi = T(2) * gamma * g_etat / (T(2) * st) / share;
        g_meff += kt * gi;
        g_kt += meff * gi;
      }
    }
    // vt = vrel - n*vn, vn = vrel.n
    g_vrel = g_vrel + g_vt;
    g_n = g_n + g_vt * (-vn);
    g_vn += -dot(n, g_vt);
    g_vrel = g_vrel + n * g_vn;
    g_n = g_n + vrel * g_vn;
  }
};

// ---- one member --------------------------------------------------------------------------------
template <typename T>
struct Member {
  int64_t N, P, C;
  const T *X, *Q, *v, *w, *vm, *wm, *prm;
  const int32_t *pidx, *pseg, *widx, *wseg;
  const T *shx, *shy, *shz, *wsx, *wsy, *wsz;
  int32_t err_in;
};

template <typename T>
inline T radius(const Config& cfg, int64_t k) {
  return T(cfg.uniform ? cfg.radii[0] : cfg.radii[k % cfg.S]);
}

// Per-member scratch (reused per thread): rotation matrices, and the valid slots in slot order with
// their geometry. Only valid slots are touched; padding slots get zero force and a zeroed history.
template <typename T>
struct Work {
  std::vector<T> R;                 // (N, 9) body -> lab
  std::vector<int64_t> ps, ws;      // valid pair / wall slots
  std::vector<T> cnt;               // contacts per segment (shared damping)
  std::vector<T> fp, ti, tj;        // per valid pair slot: force on i, levers x force
};

// sphere k's arm R(q_b) off_s and centre X_b + arm (the reference's _sphere_frame, same sum order)
template <typename T>
inline void sphere(const Config& cfg, const Member<T>& m, const Work<T>& w, int64_t k, V<T>& arm, V<T>& x) {
  const int64_t b = k / cfg.S, s = k % cfg.S;
  const T* R = &w.R[9 * b];
  const double* o = &cfg.offsets[3 * s];
  arm = {R[0] * T(o[0]) + R[1] * T(o[1]) + R[2] * T(o[2]), R[3] * T(o[0]) + R[4] * T(o[1]) + R[5] * T(o[2]),
         R[6] * T(o[0]) + R[7] * T(o[1]) + R[8] * T(o[2])};
  x = load3(m.X, b) + arm;
}

template <typename T>
struct PairGeo {
  int64_t ic, jc, bi, bj;
  V<T> d, n, li, lj;
  T dist, ov, ri, rj;
};

template <typename T>
inline void pair_geometry(const Config& cfg, const Member<T>& m, const Work<T>& w, int64_t p, PairGeo<T>& g) {
  const int64_t NS = m.N * cfg.S;
  g.ic = std::min<int64_t>(m.pidx[p], NS - 1);
  g.jc = std::min<int64_t>(m.pidx[m.P + p], NS - 1);
  g.bi = g.ic / cfg.S;
  g.bj = g.jc / cfg.S;
  V<T> ai, xi, aj, xj;
  sphere(cfg, m, w, g.ic, ai, xi);
  sphere(cfg, m, w, g.jc, aj, xj);
  g.d = xj - xi;
  if (cfg.periodic) g.d = {wrap(g.d.x, cfg.period[0]), wrap(g.d.y, cfg.period[1]), wrap(g.d.z, cfg.period[2])};
  g.dist = norm(g.d);
  T den = g.dist > T(0) ? g.dist : T(1);
  g.n = {g.d.x / den, g.d.y / den, g.d.z / den};
  g.ri = radius<T>(cfg, g.ic);
  g.rj = radius<T>(cfg, g.jc);
  g.ov = g.ri + g.rj - g.dist;
  if (cfg.periodic) {
    g.li = ai + g.n * (g.ri - T(0.5) * g.ov);
    g.lj = aj - g.n * (g.rj - T(0.5) * g.ov);
  } else {
    V<T> cp = xi + g.n * (g.ri - T(0.5) * g.ov);
    g.li = cp - load3(m.X, g.bi);
    g.lj = cp - load3(m.X, g.bj);
  }
}

template <typename T>
struct WallGeo {
  int64_t sc, b;
  V<T> Nw, nc, lever;
  T ov, r;
};

template <typename T>
inline void wall_geometry(const Config& cfg, const Member<T>& m, const Work<T>& w, int64_t c, WallGeo<T>& g) {
  const int64_t NS = m.N * cfg.S;
  int64_t wi = m.widx[m.C + c];
  g.sc = std::min<int64_t>(m.widx[c], NS - 1);
  g.b = g.sc / cfg.S;
  V<T> P = {T(cfg.wall_points[3 * wi]), T(cfg.wall_points[3 * wi + 1]), T(cfg.wall_points[3 * wi + 2])};
  g.Nw = {T(cfg.wall_normals[3 * wi]), T(cfg.wall_normals[3 * wi + 1]), T(cfg.wall_normals[3 * wi + 2])};
  g.r = radius<T>(cfg, g.sc);
  V<T> arm, x;
  sphere(cfg, m, w, g.sc, arm, x);
  g.ov = g.r - dot(x - P, g.Nw);
  g.nc = -g.Nw;
  g.lever = arm + g.nc * (g.r - T(0.5) * g.ov);
}

template <typename T>
inline V<T> point_velocity(const T* v, const T* w, int64_t b, V<T> lever) {
  return load3(v, b) + cross(load3(w, b), lever);
}

template <typename T>
inline void make_pair_law(const Config& cfg, const Member<T>& m, const PairGeo<T>& g, int64_t p, T share, T mass,
                          T gamma, Law<T>& L) {
  L.ov = g.ov; L.n = g.n; L.valid = true; L.clip = cfg.clip_tension;
  L.vrel = point_velocity(m.v, m.w, g.bi, g.li) - point_velocity(m.v, m.w, g.bj, g.lj);
  L.vdisp = point_velocity(m.vm, m.wm, g.bi, g.li) - point_velocity(m.vm, m.wm, g.bj, g.lj);
  L.sh = soa(m.shx, m.shy, m.shz, p);
  L.meff = T(0.5) * mass; L.share = share;
  L.kn = m.prm[P_KN]; L.kt = m.prm[P_KT]; L.gamma = gamma; L.mu = m.prm[P_MUPP]; L.dt = m.prm[P_DT];
}

template <typename T>
inline void make_wall_law(const Config& cfg, const Member<T>& m, const WallGeo<T>& g, int64_t c, T share, T mass,
                          T gamma, Law<T>& L) {
  L.ov = g.ov; L.n = g.nc; L.valid = true; L.clip = cfg.clip_tension;
  L.vrel = point_velocity(m.v, m.w, g.b, g.lever);
  L.vdisp = point_velocity(m.vm, m.wm, g.b, g.lever);
  L.sh = soa(m.wsx, m.wsy, m.wsz, c);
  L.meff = mass; L.share = share;
  L.kn = m.prm[P_KN]; L.kt = m.prm[P_KT]; L.gamma = gamma; L.mu = m.prm[P_MUPW]; L.dt = m.prm[P_DT];
}

// The member's rotation matrices, valid slots, their geometry and shared-damping counts.
template <typename T>
struct Prepared {
  std::vector<PairGeo<T>> pg;
  std::vector<WallGeo<T>> wg;
  std::vector<T> psh, wsh;   // n_share per valid slot
};

template <typename T>
void prepare(const Config& cfg, const Member<T>& m, Work<T>& w, Prepared<T>& pr) {
  const int64_t N = m.N, NS = N * cfg.S;
  w.R.resize(9 * N);
  for (int64_t b = 0; b < N; ++b) to_matrix(m.Q + 4 * b, &w.R[9 * b]);
  w.ps.clear();
  w.ws.clear();
  for (int64_t p = 0; p < m.P; ++p)
    if (m.pidx[p] < NS) w.ps.push_back(p);
  if (!cfg.wall_normals.empty())
    for (int64_t c = 0; c < m.C; ++c)
      if (m.widx[c] < NS) w.ws.push_back(c);
  pr.pg.resize(w.ps.size());
  pr.wg.resize(w.ws.size());
  for (size_t k = 0; k < w.ps.size(); ++k) pair_geometry(cfg, m, w, w.ps[k], pr.pg[k]);
  for (size_t k = 0; k < w.ws.size(); ++k) wall_geometry(cfg, m, w, w.ws[k], pr.wg[k]);
  pr.psh.assign(w.ps.size(), T(1));
  pr.wsh.assign(w.ws.size(), T(1));
  if (!cfg.shared_damping) return;
  // counts[seg] = Σ active over the segment's slots; n_share = counts[seg of the slot]
  w.cnt.assign(std::max(m.P, m.C), T(0));
  for (size_t k = 0; k < w.ps.size(); ++k)
    if (pr.pg[k].ov > T(0)) w.cnt[m.pseg[w.ps[k]]] += T(1);
  for (size_t k = 0; k < w.ps.size(); ++k) pr.psh[k] = w.cnt[m.pseg[w.ps[k]]];
  for (size_t k = 0; k < w.ps.size(); ++k) w.cnt[m.pseg[w.ps[k]]] = T(0);
  for (size_t k = 0; k < w.ws.size(); ++k)
    if (pr.wg[k].ov > T(0)) w.cnt[m.wseg[w.ws[k]]] += T(1);
  for (size_t k = 0; k < w.ws.size(); ++k) pr.wsh[k] = w.cnt[m.wseg[w.ws[k]]];
}

template <typename T>
struct Outputs {
  T *F, *Tq, *shx, *shy, *shz, *wsx, *wsy, *wsz;
  int32_t* err;
};

template <typename T>
struct Scratch {
  Work<T> w;
  Prepared<T> pr;
};

template <typename T>
Scratch<T>& scratch() {
  thread_local Scratch<T> s;
  return s;
}

template <typename T>
void forward_member(const Config& cfg, const Member<T>& m, const Outputs<T>& o) {
  const int64_t N = m.N;
  Scratch<T>& sc = scratch<T>();
  Work<T>& w = sc.w;
  Prepared<T>& pr = sc.pr;
  prepare(cfg, m, w, pr);
  const T mass = m.prm[P_DENSITY] * T(cfg.volume);
  const T gamma = damping_ratio<T>(m.prm[P_E], nullptr);
  const size_t np = w.ps.size();
  std::fill(o.shx, o.shx + m.P, T(0));
  std::fill(o.shy, o.shy + m.P, T(0));
  std::fill(o.shz, o.shz + m.P, T(0));
  w.fp.resize(3 * np); w.ti.resize(3 * np); w.tj.resize(3 * np);
  T deepest = 0;
  for (size_t k = 0; k < np; ++k) {
    const PairGeo<T>& g = pr.pg[k];
    const int64_t p = w.ps[k];
    Law<T> L;
    make_pair_law(cfg, m, g, p, pr.psh[k], mass, gamma, L);
    L.forward();
    V<T> a = cross(g.li, L.force), b = cross(g.lj, L.force);
    for (int c = 0; c < 3; ++c) {
      w.fp[3 * k + c] = (&L.force.x)[c]; w.ti[3 * k + c] = (&a.x)[c]; w.tj[3 * k + c] = (&b.x)[c];
    }
    o.shx[p] = L.xi_out.x; o.shy[p] = L.xi_out.y; o.shz[p] = L.xi_out.z;
    if (g.ov > T(0)) deepest = std::max(deepest, g.ov / std::min(g.ri, g.rj));
  }
  std::fill(o.F, o.F + 3 * N, T(0));
  std::fill(o.Tq, o.Tq + 3 * N, T(0));
  // the reference's scatter order: body i of every slot, then body j, then the walls
  for (size_t k = 0; k < np; ++k) {
    add3(o.F, pr.pg[k].bi, load3(w.fp.data(), k));
    add3(o.Tq, pr.pg[k].bi, load3(w.ti.data(), k));
  }
  for (size_t k = 0; k < np; ++k) {
    add3(o.F, pr.pg[k].bj, -load3(w.fp.data(), k));
    add3(o.Tq, pr.pg[k].bj, -load3(w.tj.data(), k));
  }
  if (!cfg.wall_normals.empty()) {
    std::fill(o.wsx, o.wsx + m.C, T(0));
    std::fill(o.wsy, o.wsy + m.C, T(0));
    std::fill(o.wsz, o.wsz + m.C, T(0));
    for (size_t k = 0; k < w.ws.size(); ++k) {
      const WallGeo<T>& g = pr.wg[k];
      const int64_t c = w.ws[k];
      Law<T> L;
      make_wall_law(cfg, m, g, c, pr.wsh[k], mass, gamma, L);
      L.forward();
      o.wsx[c] = L.xi_out.x; o.wsy[c] = L.xi_out.y; o.wsz[c] = L.xi_out.z;
      add3(o.F, g.b, L.force);
      add3(o.Tq, g.b, cross(g.lever, L.force));
      if (g.ov > T(0)) deepest = std::max(deepest, g.ov / g.r);
    }
  } else {   // no walls: the histories pass through (the reference returns them unchanged)
    std::copy(m.wsx, m.wsx + m.C, o.wsx);
    std::copy(m.wsy, m.wsy + m.C, o.wsy);
    std::copy(m.wsz, m.wsz + m.C, o.wsz);
  }
  int32_t err = m.err_in;
  if (deepest > T(cfg.max_overlap)) err |= 16;   // errors.Flag.OVERLAP_TOO_DEEP
  *o.err = err;
}

template <typename T>
struct Grads {
  const T *gF, *gT, *gshx, *gshy, *gshz, *gwsx, *gwsy, *gwsz;   // output cotangents
  T *X, *Q, *v, *w, *vm, *wm, *prm, *shx, *shy, *shz, *wsx, *wsy, *wsz;   // input cotangents
};

// cotangent g of sphere k's centre (and, separately, of its arm) onto X_b and the body's dL/dR
template <typename T>
inline void sphere_vjp(const Config& cfg, std::vector<T>& GR, T* gX, int64_t k, V<T> g_x, V<T> g_arm) {
  const int64_t b = k / cfg.S, s = k % cfg.S;
  const double* o = &cfg.offsets[3 * s];
  add3(gX, b, g_x);
  V<T> ga = g_arm + g_x;
  T* G = &GR[9 * b];
  for (int c = 0; c < 3; ++c) {
    T gc = (&ga.x)[c];
    G[3 * c] += gc * T(o[0]); G[3 * c + 1] += gc * T(o[1]); G[3 * c + 2] += gc * T(o[2]);
  }
}

template <typename T>
void backward_member(const Config& cfg, const Member<T>& m, const Grads<T>& g) {
  const int64_t N = m.N;
  Scratch<T>& sc = scratch<T>();
  Work<T>& w = sc.w;
  Prepared<T>& pr = sc.pr;
  prepare(cfg, m, w, pr);
  T dgde = 0;
  const T mass = m.prm[P_DENSITY] * T(cfg.volume);
  const T gamma = damping_ratio<T>(m.prm[P_E], &dgde);
  for (T* a : {g.X, g.v, g.w, g.vm, g.wm}) std::fill(a, a + 3 * N, T(0));
  std::fill(g.Q, g.Q + 4 * N, T(0));
  std::fill(g.prm, g.prm + N_PARAMS, T(0));
  for (T* a : {g.shx, g.shy, g.shz}) std::fill(a, a + m.P, T(0));
  std::vector<T> GR(9 * N, T(0));
  T g_meff_pp = 0, g_meff_pw = 0, g_gamma = 0;
  for (size_t k = 0; k < w.ps.size(); ++k) {
    const PairGeo<T>& q = pr.pg[k];
    const int64_t p = w.ps[k];
    Law<T> L;
    make_pair_law(cfg, m, q, p, pr.psh[k], mass, gamma, L);
    L.forward();
    V<T> gFi = load3(g.gF, q.bi), gFj = load3(g.gF, q.bj), gTi = load3(g.gT, q.bi), gTj = load3(g.gT, q.bj);
    // F_bi += f, F_bj -= f, T_bi += li x f, T_bj -= lj x f
    V<T> G = gFi - gFj + cross(gTi, q.li) - cross(gTj, q.lj);
    V<T> g_li = cross(L.force, gTi), g_lj = -cross(L.force, gTj);
    L.backward(G, soa(g.gshx, g.gshy, g.gshz, p));
    g.shx[p] = L.g_sh.x; g.shy[p] = L.g_sh.y; g.shz[p] = L.g_sh.z;
    g_meff_pp += L.g_meff; g_gamma += L.g_gamma;
    g.prm[P_KN] += L.g_kn; g.prm[P_KT] += L.g_kt; g.prm[P_MUPP] += L.g_mu; g.prm[P_DT] += L.g_dt;
    // v_rel = (v_bi + w_bi x li) - (v_bj + w_bj x lj); the same for v_disp with (vm, wm)
    add3(g.v, q.bi, L.g_vrel); add3(g.v, q.bj, -L.g_vrel);
    add3(g.w, q.bi, cross(q.li, L.g_vrel)); add3(g.w, q.bj, -cross(q.lj, L.g_vrel));
    g_li = g_li + cross(L.g_vrel, load3(m.w, q.bi));
    g_lj = g_lj - cross(L.g_vrel, load3(m.w, q.bj));
    add3(g.vm, q.bi, L.g_vdisp); add3(g.vm, q.bj, -L.g_vdisp);
    add3(g.wm, q.bi, cross(q.li, L.g_vdisp)); add3(g.wm, q.bj, -cross(q.lj, L.g_vdisp));
    g_li = g_li + cross(L.g_vdisp, load3(m.wm, q.bi));
    g_lj = g_lj - cross(L.g_vdisp, load3(m.wm, q.bj));
    // li = arm_i + n (ri - ov/2), lj = arm_j - n (rj - ov/2)  (the reference's non-periodic form
    // cp - X_b is the same function of the inputs)
    V<T> g_n = L.g_n + g_li * (q.ri - T(0.5) * q.ov) - g_lj * (q.rj - T(0.5) * q.ov);
    T g_ov = L.g_ov - T(0.5) * dot(q.n, g_li) + T(0.5) * dot(q.n, g_lj);
    // ov = ri + rj - |d|, n = d / |d|, d = x_j - x_i
    V<T> gd{0, 0, 0};
    if (q.dist > T(0)) gd = (g_n - q.n * dot(q.n, g_n)) * (T(1) / q.dist) + q.n * (-g_ov);
    sphere_vjp(cfg, GR, g.X, q.jc, gd, g_lj);
    sphere_vjp(cfg, GR, g.X, q.ic, -gd, g_li);
  }
  if (!cfg.wall_normals.empty()) {
    for (T* a : {g.wsx, g.wsy, g.wsz}) std::fill(a, a + m.C, T(0));
    for (size_t k = 0; k < w.ws.size(); ++k) {
      const WallGeo<T>& q = pr.wg[k];
      const int64_t c = w.ws[k];
      Law<T> L;
      make_wall_law(cfg, m, q, c, pr.wsh[k], mass, gamma, L);
      L.forward();
      V<T> gF = load3(g.gF, q.b), gT = load3(g.gT, q.b);
      V<T> G = gF + cross(gT, q.lever);
      V<T> g_l = cross(L.force, gT);
      L.backward(G, soa(g.gwsx, g.gwsy, g.gwsz, c));
      g.wsx[c] = L.g_sh.x; g.wsy[c] = L.g_sh.y; g.wsz[c] = L.g_sh.z;
      g_meff_pw += L.g_meff; g_gamma += L.g_gamma;
      g.prm[P_KN] += L.g_kn; g.prm[P_KT] += L.g_kt; g.prm[P_MUPW] += L.g_mu; g.prm[P_DT] += L.g_dt;
      add3(g.v, q.b, L.g_vrel);
      add3(g.w, q.b, cross(q.lever, L.g_vrel));
      g_l = g_l + cross(L.g_vrel, load3(m.w, q.b));
      add3(g.vm, q.b, L.g_vdisp);
      add3(g.wm, q.b, cross(q.lever, L.g_vdisp));
      g_l = g_l + cross(L.g_vdisp, load3(m.wm, q.b));
      // lever = arm + nc (r - ov/2); ov = r - (x - P).N
      T g_ov = L.g_ov - T(0.5) * dot(q.nc, g_l);
      sphere_vjp(cfg, GR, g.X, q.sc, q.Nw * (-g_ov), g_l);
    }
  } else {
    std::copy(g.gwsx, g.gwsx + m.C, g.wsx);
    std::copy(g.gwsy, g.gwsy + m.C, g.wsy);
    std::copy(g.gwsz, g.gwsz + m.C, g.wsz);
  }
  g.prm[P_DENSITY] += T(cfg.volume) * (T(0.5) * g_meff_pp + g_meff_pw);
  g.prm[P_E] += g_gamma * dgde;
  for (int64_t b = 0; b < N; ++b) to_matrix_vjp(m.Q + 4 * b, &GR[9 * b], g.Q + 4 * b);
}

// ---- FFI plumbing -------------------------------------------------------------------------------
Config read_config(int64_t S, ffi::Span<const double> offsets, ffi::Span<const double> radii,
                   ffi::Span<const double> wall_points, ffi::Span<const double> wall_normals,
                   ffi::Span<const double> period, int64_t flags, double max_overlap, double volume) {
  Config c;
  c.S = S;
  c.offsets.assign(offsets.begin(), offsets.end());
  c.radii.assign(radii.begin(), radii.end());
  c.wall_points.assign(wall_points.begin(), wall_points.end());
  c.wall_normals.assign(wall_normals.begin(), wall_normals.end());
  for (int a = 0; a < 3; ++a) { c.period[a] = period[a]; c.periodic |= period[a] > 0; }
  c.uniform = (flags & 1) != 0;
  c.shared_damping = (flags & 2) != 0;
  c.clip_tension = (flags & 4) != 0;
  c.max_overlap = max_overlap;
  c.volume = volume;
  return c;
}


template <typename T>
Member<T> member_at(const ffi::RemainingArgs& args, int64_t b, int64_t N, int64_t P, int64_t C) {
  auto ptr = [&](size_t k, int64_t stride) { return args.get<ffi::AnyBuffer>(k).value().template typed_data<T>() + b * stride; };
  auto iptr = [&](size_t k, int64_t stride) { return args.get<ffi::AnyBuffer>(k).value().template typed_data<int32_t>() + b * stride; };
  Member<T> m;
  m.N = N; m.P = P; m.C = C;
  m.X = ptr(0, 3 * N); m.Q = ptr(1, 4 * N); m.v = ptr(2, 3 * N); m.w = ptr(3, 3 * N);
  m.vm = ptr(4, 3 * N); m.wm = ptr(5, 3 * N); m.prm = ptr(6, N_PARAMS);
  m.pidx = iptr(7, 2 * P); m.shx = ptr(8, P); m.shy = ptr(9, P); m.shz = ptr(10, P); m.pseg = iptr(11, P);
  m.widx = iptr(12, 2 * C); m.wsx = ptr(13, C); m.wsy = ptr(14, C); m.wsz = ptr(15, C); m.wseg = iptr(16, C);
  m.err_in = *iptr(17, 1);
  return m;
}

struct Sizes {
  int64_t B, N, P, C;
};

Sizes sizes_of(const ffi::RemainingArgs& args) {
  auto pos = args.get<ffi::AnyBuffer>(0).value().dimensions();
  auto pidx = args.get<ffi::AnyBuffer>(7).value().dimensions();
  auto widx = args.get<ffi::AnyBuffer>(12).value().dimensions();
  Sizes s;
  s.N = pos[pos.size() - 2];
  s.P = pidx[pidx.size() - 1];
  s.C = widx[widx.size() - 1];
  s.B = 1;
  for (size_t a = 0; a + 2 < pos.size(); ++a) s.B *= pos[a];
  return s;
}

template <typename T>
ffi::Error forward_typed(ffi::ThreadPool& pool, const Config& cfg, const ffi::RemainingArgs& args,
                         ffi::RemainingRets& rets) {
  Sizes z = sizes_of(args);
  auto out = [&](size_t k) { return rets.get<ffi::AnyBuffer>(k).value()->template typed_data<T>(); };
  T *F = out(0), *Tq = out(1), *sx = out(2), *sy = out(3), *sz = out(4), *wx = out(5), *wy = out(6), *wz = out(7);
  int32_t* err = rets.get<ffi::AnyBuffer>(8).value()->template typed_data<int32_t>();
  parallel_members(pool, z.B, [&](int64_t b) {
    Member<T> m = member_at<T>(args, b, z.N, z.P, z.C);
    Outputs<T> o{F + 3 * z.N * b, Tq + 3 * z.N * b, sx + z.P * b, sy + z.P * b, sz + z.P * b,
                 wx + z.C * b, wy + z.C * b, wz + z.C * b, err + b};
    forward_member(cfg, m, o);
  });
  return ffi::Error::Success();
}

template <typename T>
ffi::Error backward_typed(ffi::ThreadPool& pool, const Config& cfg, const ffi::RemainingArgs& args,
                          ffi::RemainingRets& rets) {
  Sizes z = sizes_of(args);
  auto in = [&](size_t k) { return args.get<ffi::AnyBuffer>(k).value().template typed_data<T>(); };
  auto out = [&](size_t k) { return rets.get<ffi::AnyBuffer>(k).value()->template typed_data<T>(); };
  // cotangents of (force, torque, pair shear x/y/z, wall shear x/y/z) follow the 18 primal inputs
  parallel_members(pool, z.B, [&](int64_t b) {
    Member<T> m = member_at<T>(args, b, z.N, z.P, z.C);
    const int64_t N3 = 3 * z.N * b, Pb = z.P * b, Cb = z.C * b;
    Grads<T> g{in(18) + N3, in(19) + N3, in(20) + Pb, in(21) + Pb, in(22) + Pb, in(23) + Cb, in(24) + Cb, in(25) + Cb,
               out(0) + N3, out(1) + 4 * z.N * b, out(2) + N3, out(3) + N3, out(4) + N3, out(5) + N3,
               out(6) + N_PARAMS * b, out(7) + Pb, out(8) + Pb, out(9) + Pb, out(10) + Cb, out(11) + Cb, out(12) + Cb};
    backward_member(cfg, m, g);
  });
  return ffi::Error::Success();
}

ffi::Error ContactForward(ffi::ThreadPool pool, ffi::RemainingArgs args, ffi::RemainingRets rets, int64_t S,
                          ffi::Span<const double> offsets, ffi::Span<const double> radii,
                          ffi::Span<const double> wall_points, ffi::Span<const double> wall_normals,
                          ffi::Span<const double> period, int64_t flags, double max_overlap, double volume) {
  Config cfg = read_config(S, offsets, radii, wall_points, wall_normals, period, flags, max_overlap, volume);
  auto dtype = args.get<ffi::AnyBuffer>(0).value().element_type();
  if (dtype == ffi::DataType::F32) return forward_typed<float>(pool, cfg, args, rets);
  if (dtype == ffi::DataType::F64) return forward_typed<double>(pool, cfg, args, rets);
  return ffi::Error::InvalidArgument("dem_contact: float32 or float64 only");
}

ffi::Error ContactBackward(ffi::ThreadPool pool, ffi::RemainingArgs args, ffi::RemainingRets rets, int64_t S,
                           ffi::Span<const double> offsets, ffi::Span<const double> radii,
                           ffi::Span<const double> wall_points, ffi::Span<const double> wall_normals,
                           ffi::Span<const double> period, int64_t flags, double max_overlap, double volume) {
  Config cfg = read_config(S, offsets, radii, wall_points, wall_normals, period, flags, max_overlap, volume);
  auto dtype = args.get<ffi::AnyBuffer>(0).value().element_type();
  if (dtype == ffi::DataType::F32) return backward_typed<float>(pool, cfg, args, rets);
  if (dtype == ffi::DataType::F64) return backward_typed<double>(pool, cfg, args, rets);
  return ffi::Error::InvalidArgument("dem_contact: float32 or float64 only");
}

}  // namespace

#define CONTACT_BINDING                                                     \
  IBMDEM_SHAPE_BINDING.Attr<int64_t>("flags").Attr<double>("max_overlap").Attr<double>("volume")

XLA_FFI_DEFINE_HANDLER_SYMBOL(IbmdemDemContactFwd, ContactForward, CONTACT_BINDING);
XLA_FFI_DEFINE_HANDLER_SYMBOL(IbmdemDemContactBwd, ContactBackward, CONTACT_BINDING);
