// The DEM's Verlet-list update as an XLA FFI custom call (CPU): the same function as the reference
// ibmdem_jax.dem.model._pairs_update (ibmdem_jax.dem.neighbours.build_lists), and its adjoint.
//
// Physics contract. Rebuild when any sphere centre moved more than REBUILD_FRACTION x skin since
// the last build (under vmap: when any member's did, every member rebuilds, as
// neighbours.batch_any makes the reference do). A rebuild lists, in the reference's order and with
// its counts and truncation:
//   stage 1: body pairs i < j (row-major) with centres closer than 2 R_b + skin;
//   stage 2: per listed body pair, the sphere pairs (a, b) row-major closer than r_a + r_b + skin,
//            with the dense rank of the body pair as segment (padding continues the rank);
//   walls:   per (body, wall) row, the spheres whose gap to the wall is below r + skin;
// records what each stage needed (so an overflow is data: error bit NEIGHBOUR_OVERFLOW), stores the
// sphere centres as the new reference, and carries the tangential springs to the new slots by key
// (a binary search per new slot, remap_sorted). Stage 2 first drops the spheres of either body that
// cannot reach the other body's bounding sphere (a necessary condition with a margin), then applies
// the reference's exact test to the rest, so the lists are the same.
//
// Adjoint: the springs' remap is a gather, its transpose a scatter-add; the stored reference is the
// sphere frame of the new pose (its cotangent goes to the poses through R(q)); without a rebuild
// every output is its input.
#include <cstdint>
#include <memory>
#include <vector>

#include "common.h"

namespace {

using namespace ibmdem;

constexpr uint64_t SENTINEL64 = ~uint64_t(0);
// stage 1 bins the body centres into cells of side >= 2 R_b + skin from this many bodies on (below
// it the all-pairs loop is as fast; ibmdem bench dem-pour --scaling); both give the same list
constexpr int64_t CELL_LIST_FROM = 512;

struct Config {
  int64_t S = 1;
  std::vector<double> offsets, radii, wall_points, wall_normals;
  double period[3] = {0, 0, 0};
  bool periodic = false;
  double bounding = 0, skin = 0, fraction = 0.45;
};

struct Sizes {
  int64_t B, N, NS, Cb, P, C;
};

template <typename T>
struct In {
  const T *X, *Q, *ref, *shx, *shy, *shz, *wsx, *wsy, *wsz;
  const int32_t *bpairs, *needed, *pidx, *pseg, *widx, *wseg;
  int32_t err;
};

template <typename T>
struct Out {
  T *ref, *shx, *shy, *shz, *wsx, *wsy, *wsz;
  int32_t *bpairs, *needed, *pidx, *pseg, *widx, *wseg, *err, *rebuilt;
};

// sphere centres (3, NS) components first, as the reference's _sphere_frame
template <typename T>
void sphere_centres(const Config& cfg, int64_t N, const T* X, const T* Q, T* xs) {
  const int64_t S = cfg.S, NS = N * S;
  for (int64_t b = 0; b < N; ++b) {
    T R[9];
    to_matrix(Q + 4 * b, R);
    for (int64_t s = 0; s < S; ++s) {
      const double* o = &cfg.offsets[3 * s];
      for (int c = 0; c < 3; ++c)
        xs[c * NS + b * S + s] = X[3 * b + c] + (R[3 * c] * T(o[0]) + R[3 * c + 1] * T(o[1]) + R[3 * c + 2] * T(o[2]));
    }
  }
}

template <typename T>
bool needs_rebuild(const Config& cfg, int64_t NS, const T* xs, const T* ref) {
  const T thr = T((cfg.fraction * cfg.skin) * (cfg.fraction * cfg.skin));
  for (int64_t k = 0; k < NS; ++k) {
    T dx = wrap(xs[k] - ref[k], cfg.period[0]);
    T dy = wrap(xs[NS + k] - ref[NS + k], cfg.period[1]);
    T dz = wrap(xs[2 * NS + k] - ref[2 * NS + k], cfg.period[2]);
    if (dx * dx + dy * dy + dz * dz > thr) return true;
  }
  return false;
}

// the reference's pair key ((b_i N + b_j) S + a) S + b, in 64 bits (the reference splits it in two
// 32-bit words when (N S)^2 does not fit one; the order is the same)
inline uint64_t pair_key(int32_t i, int32_t j, int64_t N, int64_t S) {
  const int64_t NS = N * S;
  if (i >= NS) return SENTINEL64;
  uint64_t ic = uint64_t(std::min<int64_t>(i, NS - 1)), jc = uint64_t(std::min<int64_t>(j, NS - 1));
  uint64_t s = uint64_t(S);
  return ((ic / s) * uint64_t(N) + jc / s) * (s * s) + (ic % s) * s + jc % s;
}

inline uint64_t wall_key(int32_t sph, int32_t wall, int64_t NS, int64_t S, int64_t W) {
  if (sph >= NS) return SENTINEL64;
  uint64_t sc = uint64_t(std::min<int64_t>(sph, NS - 1)), s = uint64_t(S);
  return ((sc / s) * uint64_t(W) + uint64_t(wall)) * s + sc % s;
}

// for each new slot the old slot holding the same key, or -1 (remap_sorted)
template <typename K>
void key_map(const K* old_keys, int64_t n_old, const K* new_keys, int64_t n_new, int64_t* pos) {
  const K sentinel = ~K(0);
  for (int64_t k = 0; k < n_new; ++k) {
    int64_t p = std::lower_bound(old_keys, old_keys + n_old, new_keys[k]) - old_keys;
    p = std::min<int64_t>(std::max<int64_t>(p, 0), n_old - 1);
    pos[k] = (old_keys[p] == new_keys[k] && new_keys[k] != sentinel) ? p : -1;
  }
}

template <typename T>
inline T image_sq(T d, double L) {
  T w = wrap(d, L);
  return w * w;
}

// Stage 1's O(N) broad phase: body centres binned (counting sort) into cells of side >= reach, per
// axis over the centres' extent (a periodic axis over its period, wrapped); the candidates of body i
// are the bodies of its own and the adjacent cells. Every pair closer than reach is a candidate (a
// cell index is floor(x / h) clamped, which moves two centres closer than h at most one cell apart),
// and a body's later candidates come out sorted, so the list is the all-pairs loop's.
struct CellList {
  int64_t n[3] = {1, 1, 1};
  bool per[3] = {false, false, false};
  std::vector<int64_t> cell, start;
  std::vector<int32_t> sorted;

  template <typename T>
  CellList(const Config& cfg, const T* X, int64_t N, double reach) : cell(N) {
    double lo[3], h[3];
    for (int c = 0; c < 3; ++c) {
      per[c] = cfg.period[c] > 0;
      double a = 0, b = cfg.period[c];
      if (!per[c]) {
        a = 1e300; b = -1e300;
        for (int64_t i = 0; i < N; ++i) {
          double x = double(X[3 * i + c]);
          if (std::isfinite(x)) { a = std::min(a, x); b = std::max(b, x); }
        }
        if (a > b) a = b = 0;
      }
      // at most ~2 N cells in all; a periodic axis needs 3 cells for distinct neighbours
      double cap = std::max(1.0, std::cbrt(2.0 * double(N)) * 4.0);
      n[c] = int64_t(std::min(cap, std::max(1.0, std::floor((b - a) / reach))));
      if (per[c] && n[c] < 3) n[c] = 1;
      lo[c] = a;
      h[c] = n[c] > 1 ? (b - a) / double(n[c]) : 1.0;
    }
    const int64_t total = n[0] * n[1] * n[2];
    std::vector<int64_t> count(total + 1, 0);
    for (int64_t i = 0; i < N; ++i) {
      int64_t id = 0;
      for (int c = 2; c >= 0; --c) {
        double x = double(X[3 * i + c]);
        if (per[c]) x = x - cfg.period[c] * std::floor(x / cfg.period[c]);
        double f = std::isfinite(x) && n[c] > 1 ? std::floor((x - lo[c]) / h[c]) : 0.0;
        int64_t k = int64_t(std::min(std::max(f, 0.0), double(n[c] - 1)));
        id = id * n[c] + k;
      }
      cell[i] = id;
      ++count[id + 1];
    }
    start.assign(total + 1, 0);
    for (int64_t k = 0; k < total; ++k) start[k + 1] = start[k] + count[k + 1];
    sorted.resize(N);
    std::vector<int64_t> fill(start.begin(), start.end() - 1);
    for (int64_t i = 0; i < N; ++i) sorted[fill[cell[i]]++] = int32_t(i);  // ascending i within a cell
  }

  void later_neighbours(int64_t i, std::vector<int32_t>& js) const {
    js.clear();
    int64_t c0[3];
    int64_t id = cell[i];
    for (int c = 0; c < 3; ++c) { c0[c] = id % n[c]; id /= n[c]; }
    for (int64_t dz = -1; dz <= 1; ++dz)
      for (int64_t dy = -1; dy <= 1; ++dy)
        for (int64_t dx = -1; dx <= 1; ++dx) {
          const int64_t d[3] = {dx, dy, dz};
          int64_t k[3];
          bool ok = true;
          for (int c = 0; c < 3 && ok; ++c) {
            if (n[c] == 1) { ok = d[c] == 0; k[c] = 0; continue; }
            k[c] = c0[c] + d[c];
            if (per[c]) k[c] = (k[c] + n[c]) % n[c];
            else ok = k[c] >= 0 && k[c] < n[c];
          }
          if (!ok) continue;
          const int64_t nb = (k[2] * n[1] + k[1]) * n[0] + k[0];
          for (int64_t m = start[nb]; m < start[nb + 1]; ++m)
            if (sorted[m] > i) js.push_back(sorted[m]);
        }
    std::sort(js.begin(), js.end());
  }
};

template <typename T>
void build(const Config& cfg, const Sizes& z, const T* X, const T* xs, Out<T>& o) {
  const int64_t N = z.N, S = cfg.S, NS = z.NS;
  const int64_t W = int64_t(cfg.wall_normals.size() / 3);
  int32_t n_b = 0, n_s = 0, n_w = 0;
  // stage 1
  std::vector<int32_t> bi, bj;
  if (N > 1) {
    const T cut1 = T((2.0 * cfg.bounding + cfg.skin) * (2.0 * cfg.bounding + cfg.skin));
    auto test = [&](int64_t i, int64_t j) {
      T d2 = image_sq(X[3 * i] - X[3 * j], cfg.period[0]) + image_sq(X[3 * i + 1] - X[3 * j + 1], cfg.period[1]);
      d2 = d2 + image_sq(X[3 * i + 2] - X[3 * j + 2], cfg.period[2]);
      if (d2 < cut1) {
        if (n_b < z.Cb) { bi.push_back(int32_t(i)); bj.push_back(int32_t(j)); }
        ++n_b;
      }
    };
    if (N < CELL_LIST_FROM) {
      for (int64_t i = 0; i < N; ++i)
        for (int64_t j = i + 1; j < N; ++j) test(i, j);
    } else {
      CellList cells(cfg, X, N, 2.0 * cfg.bounding + cfg.skin);
      std::vector<int32_t> js;
      for (int64_t i = 0; i < N; ++i) {
        cells.later_neighbours(i, js);  // every j > i within one cell, ascending
        for (int32_t j : js) test(i, j);
      }
    }
  }
  const int64_t listed = int64_t(bi.size());
  for (int64_t p = 0; p < z.Cb; ++p) {
    o.bpairs[p] = p < listed ? bi[p] : int32_t(N);
    o.bpairs[z.Cb + p] = p < listed ? bj[p] : int32_t(N);
  }
  // stage 2
  std::vector<T> cut2(S * S);
  for (int64_t a = 0; a < S; ++a)
    for (int64_t b = 0; b < S; ++b) {
      double c = cfg.radii[a] + cfg.radii[b] + cfg.skin;
      cut2[a * S + b] = T(c * c);
    }
  std::vector<int64_t> A, Bv;
  int64_t slot = 0, seg = -1, last_p = -1;
  auto near_body = [&](int64_t k, int64_t body, double reach) {
    T dx = wrap(xs[k] - X[3 * body], cfg.period[0]), dy = wrap(xs[NS + k] - X[3 * body + 1], cfg.period[1]);
    T dz = wrap(xs[2 * NS + k] - X[3 * body + 2], cfg.period[2]);
    return double(dx * dx + dy * dy + dz * dz) < reach * reach;
  };
  for (int64_t p = 0; p < listed; ++p) {
    const int64_t i = bi[p], j = bj[p];
    A.clear();
    Bv.clear();
    for (int64_t a = 0; a < S; ++a)
      if (near_body(i * S + a, j, (cfg.radii[a] + cfg.bounding + cfg.skin) * 1.01 + 1e-9)) A.push_back(a);
    if (A.empty()) continue;
    for (int64_t b = 0; b < S; ++b)
      if (near_body(j * S + b, i, (cfg.radii[b] + cfg.bounding + cfg.skin) * 1.01 + 1e-9)) Bv.push_back(b);
    for (int64_t a : A)
      for (int64_t b : Bv) {
        const int64_t ka = i * S + a, kb = j * S + b;
        T dd = image_sq(xs[ka] - xs[kb], cfg.period[0]) + image_sq(xs[NS + ka] - xs[NS + kb], cfg.period[1]);
        dd = dd + image_sq(xs[2 * NS + ka] - xs[2 * NS + kb], cfg.period[2]);
        if (dd < cut2[a * S + b]) {
          if (slot < z.P) {
            if (p != last_p) { ++seg; last_p = p; }
            o.pidx[slot] = int32_t(ka);
            o.pidx[z.P + slot] = int32_t(kb);
            o.pseg[slot] = int32_t(seg);
            ++slot;
          }
          ++n_s;
        }
      }
  }
  // padding: pair index NS; its body-pair row is the last (cap_b - 1), so the dense rank continues
  const int32_t pad_seg = int32_t(slot == 0 ? 0 : (last_p == z.Cb - 1 ? seg : seg + 1));
  for (int64_t k = slot; k < z.P; ++k) {
    o.pidx[k] = o.pidx[z.P + k] = int32_t(NS);
    o.pseg[k] = pad_seg;
  }
  // walls: rows (body, wall), columns the body's spheres
  if (W > 0) {
    int64_t ws = 0, wseg = -1, last_row = -1;
    const T skin = T(cfg.skin);
    for (int64_t b = 0; b < N; ++b)
      for (int64_t w = 0; w < W; ++w) {
        const double* P = &cfg.wall_points[3 * w];
        const double* nrm = &cfg.wall_normals[3 * w];
        const int64_t row = b * W + w;
        for (int64_t s = 0; s < S; ++s) {
          const int64_t k = b * S + s;
          T gap = T(0);
          bool first = true;
          for (int c = 0; c < 3; ++c)
            if (nrm[c] != 0.0) {
              T t = (xs[c * NS + k] - T(P[c])) * T(nrm[c]);
              gap = first ? t : gap + t;
              first = false;
            }
          gap = (gap - T(cfg.radii[s])) - skin;
          if (gap < T(0)) {
            if (ws < z.C) {
              if (row != last_row) { ++wseg; last_row = row; }
              o.widx[ws] = int32_t(k);
              o.widx[z.C + ws] = int32_t(w);
              o.wseg[ws] = int32_t(wseg);
              ++ws;
            }
            ++n_w;
          }
        }
      }
    const int32_t pad = int32_t(ws == 0 ? 0 : (last_row == N * W - 1 ? wseg : wseg + 1));
    for (int64_t k = ws; k < z.C; ++k) {
      o.widx[k] = int32_t(NS);
      o.widx[z.C + k] = 0;
      o.wseg[k] = pad;
    }
  }
  o.needed[0] = n_b;
  o.needed[1] = n_s;
  o.needed[2] = n_w;
}

template <typename T>
void rebuild_member(const Config& cfg, const Sizes& z, const In<T>& in, const T* xs, Out<T>& o) {
  const int64_t W = int64_t(cfg.wall_normals.size() / 3);
  build(cfg, z, in.X, xs, o);
  if (W == 0) {   // a wall-less scene: padding only (as build_lists)
    for (int64_t k = 0; k < z.C; ++k) { o.widx[k] = int32_t(z.NS); o.widx[z.C + k] = 0; o.wseg[k] = 0; }
  }
  std::copy(xs, xs + 3 * z.NS, o.ref);
  // springs to the new slots by key
  std::vector<uint64_t> ko(std::max(z.P, z.C)), kn(std::max(z.P, z.C));
  std::vector<int64_t> pos(std::max(z.P, z.C));
  for (int64_t k = 0; k < z.P; ++k) {
    ko[k] = pair_key(in.pidx[k], in.pidx[z.P + k], z.N, cfg.S);
    kn[k] = pair_key(o.pidx[k], o.pidx[z.P + k], z.N, cfg.S);
  }
  key_map(ko.data(), z.P, kn.data(), z.P, pos.data());
  for (int64_t k = 0; k < z.P; ++k) {
    o.shx[k] = pos[k] >= 0 ? in.shx[pos[k]] : T(0);
    o.shy[k] = pos[k] >= 0 ? in.shy[pos[k]] : T(0);
    o.shz[k] = pos[k] >= 0 ? in.shz[pos[k]] : T(0);
  }
  const int64_t Wk = std::max<int64_t>(W, 1);
  for (int64_t k = 0; k < z.C; ++k) {
    ko[k] = wall_key(in.widx[k], in.widx[z.C + k], z.NS, cfg.S, Wk);
    kn[k] = wall_key(o.widx[k], o.widx[z.C + k], z.NS, cfg.S, Wk);
  }
  key_map(ko.data(), z.C, kn.data(), z.C, pos.data());
  for (int64_t k = 0; k < z.C; ++k) {
    o.wsx[k] = pos[k] >= 0 ? in.wsx[pos[k]] : T(0);
    o.wsy[k] = pos[k] >= 0 ? in.wsy[pos[k]] : T(0);
    o.wsz[k] = pos[k] >= 0 ? in.wsz[pos[k]] : T(0);
  }
  bool over = o.needed[0] > z.Cb || o.needed[1] > z.P || o.needed[2] > z.C;
  *o.err = in.err | (over ? 1 : 0);   // errors.Flag.NEIGHBOUR_OVERFLOW
  *o.rebuilt = 1;
}

template <typename T>
void keep_member(const Sizes& z, const In<T>& in, Out<T>& o) {
  std::copy(in.ref, in.ref + 3 * z.NS, o.ref);
  std::copy(in.bpairs, in.bpairs + 2 * z.Cb, o.bpairs);
  std::copy(in.needed, in.needed + 3, o.needed);
  std::copy(in.pidx, in.pidx + 2 * z.P, o.pidx);
  std::copy(in.shx, in.shx + z.P, o.shx);
  std::copy(in.shy, in.shy + z.P, o.shy);
  std::copy(in.shz, in.shz + z.P, o.shz);
  std::copy(in.pseg, in.pseg + z.P, o.pseg);
  std::copy(in.widx, in.widx + 2 * z.C, o.widx);
  std::copy(in.wsx, in.wsx + z.C, o.wsx);
  std::copy(in.wsy, in.wsy + z.C, o.wsy);
  std::copy(in.wsz, in.wsz + z.C, o.wsz);
  std::copy(in.wseg, in.wseg + z.C, o.wseg);
  *o.err = in.err;
  *o.rebuilt = 0;
}

Config read_config(int64_t S, ffi::Span<const double> offsets, ffi::Span<const double> radii,
                   ffi::Span<const double> wall_points, ffi::Span<const double> wall_normals,
                   ffi::Span<const double> period, double bounding, double skin, double fraction) {
  Config c;
  c.S = S;
  c.offsets.assign(offsets.begin(), offsets.end());
  c.radii.assign(radii.begin(), radii.end());
  c.wall_points.assign(wall_points.begin(), wall_points.end());
  c.wall_normals.assign(wall_normals.begin(), wall_normals.end());
  for (int a = 0; a < 3; ++a) { c.period[a] = period[a]; c.periodic |= period[a] > 0; }
  c.bounding = bounding;
  c.skin = skin;
  c.fraction = fraction;
  return c;
}

// inputs: 0 position (N,3), 1 orientation (N,4), 2 reference (3,NS), 3 body_pairs (2,Cb), 4 needed (3),
// 5 pair_idx (2,P), 6-8 pair shear x/y/z (P), 9 pair_segment (P), 10 wall_idx (2,C),
// 11-13 wall shear (C), 14 wall_segment (C), 15 error ()
Sizes sizes_of(const ffi::RemainingArgs& args) {
  auto pos = args.get<ffi::AnyBuffer>(0).value().dimensions();
  auto ref = args.get<ffi::AnyBuffer>(2).value().dimensions();
  auto bp = args.get<ffi::AnyBuffer>(3).value().dimensions();
  auto pidx = args.get<ffi::AnyBuffer>(5).value().dimensions();
  auto widx = args.get<ffi::AnyBuffer>(10).value().dimensions();
  Sizes s;
  s.N = pos[pos.size() - 2];
  s.NS = ref[ref.size() - 1];
  s.Cb = bp[bp.size() - 1];
  s.P = pidx[pidx.size() - 1];
  s.C = widx[widx.size() - 1];
  s.B = 1;
  for (size_t a = 0; a + 2 < pos.size(); ++a) s.B *= pos[a];
  return s;
}

template <typename T>
ffi::Error forward_typed(ffi::ThreadPool& pool, const Config& cfg, const ffi::RemainingArgs& args,
                         ffi::RemainingRets& rets) {
  const Sizes z = sizes_of(args);
  auto fin = [&](size_t k) { return args.get<ffi::AnyBuffer>(k).value().template typed_data<T>(); };
  auto iin = [&](size_t k) { return args.get<ffi::AnyBuffer>(k).value().template typed_data<int32_t>(); };
  auto fout = [&](size_t k) { return rets.get<ffi::AnyBuffer>(k).value()->template typed_data<T>(); };
  auto iout = [&](size_t k) { return rets.get<ffi::AnyBuffer>(k).value()->template typed_data<int32_t>(); };
  auto in_at = [&](int64_t b) {
    In<T> in;
    in.X = fin(0) + 3 * z.N * b; in.Q = fin(1) + 4 * z.N * b; in.ref = fin(2) + 3 * z.NS * b;
    in.bpairs = iin(3) + 2 * z.Cb * b; in.needed = iin(4) + 3 * b; in.pidx = iin(5) + 2 * z.P * b;
    in.shx = fin(6) + z.P * b; in.shy = fin(7) + z.P * b; in.shz = fin(8) + z.P * b; in.pseg = iin(9) + z.P * b;
    in.widx = iin(10) + 2 * z.C * b; in.wsx = fin(11) + z.C * b; in.wsy = fin(12) + z.C * b;
    in.wsz = fin(13) + z.C * b; in.wseg = iin(14) + z.C * b; in.err = iin(15)[b];
    return in;
  };
  auto out_at = [&](int64_t b) {
    Out<T> o;
    o.ref = fout(0) + 3 * z.NS * b; o.bpairs = iout(1) + 2 * z.Cb * b; o.needed = iout(2) + 3 * b;
    o.pidx = iout(3) + 2 * z.P * b; o.shx = fout(4) + z.P * b; o.shy = fout(5) + z.P * b; o.shz = fout(6) + z.P * b;
    o.pseg = iout(7) + z.P * b; o.widx = iout(8) + 2 * z.C * b; o.wsx = fout(9) + z.C * b;
    o.wsy = fout(10) + z.C * b; o.wsz = fout(11) + z.C * b; o.wseg = iout(12) + z.C * b; o.err = iout(13) + b;
    o.rebuilt = iout(14) + b;
    return o;
  };
  // pass 1: sphere centres and each member's need; pass 2: all rebuild if any needs (batch_any)
  std::vector<T> xs(3 * z.NS * z.B);
  std::vector<char> need(z.B, 0);
  parallel_members(pool, z.B, [&](int64_t b) {
    In<T> in = in_at(b);
    T* x = xs.data() + 3 * z.NS * b;
    sphere_centres(cfg, z.N, in.X, in.Q, x);
    need[b] = needs_rebuild(cfg, z.NS, x, in.ref) ? 1 : 0;
  });
  bool any = false;
  for (char c : need) any |= c != 0;
  parallel_members(pool, z.B, [&](int64_t b) {
    In<T> in = in_at(b);
    Out<T> o = out_at(b);
    if (any) rebuild_member(cfg, z, in, xs.data() + 3 * z.NS * b, o);
    else keep_member(z, in, o);
  });
  return ffi::Error::Success();
}

// backward inputs: 0 position, 1 orientation, 2 rebuilt (), 3 old pair_idx, 4 new pair_idx,
// 5 old wall_idx, 6 new wall_idx, 7 g reference (3,NS), 8-10 g pair shear, 11-13 g wall shear;
// outputs: g position, g orientation, g reference, g pair shear x/y/z, g wall shear x/y/z
template <typename T>
ffi::Error backward_typed(ffi::ThreadPool& pool, const Config& cfg, const ffi::RemainingArgs& args,
                          ffi::RemainingRets& rets) {
  auto dpos = args.get<ffi::AnyBuffer>(0).value().dimensions();
  auto dref = args.get<ffi::AnyBuffer>(7).value().dimensions();
  auto dp = args.get<ffi::AnyBuffer>(3).value().dimensions();
  auto dw = args.get<ffi::AnyBuffer>(5).value().dimensions();
  const int64_t N = dpos[dpos.size() - 2], NS = dref[dref.size() - 1], P = dp[dp.size() - 1], C = dw[dw.size() - 1];
  int64_t B = 1;
  for (size_t a = 0; a + 2 < dpos.size(); ++a) B *= dpos[a];
  const int64_t S = cfg.S, W = int64_t(cfg.wall_normals.size() / 3), Wk = std::max<int64_t>(W, 1);
  auto fin = [&](size_t k) { return args.get<ffi::AnyBuffer>(k).value().template typed_data<T>(); };
  auto iin = [&](size_t k) { return args.get<ffi::AnyBuffer>(k).value().template typed_data<int32_t>(); };
  auto fout = [&](size_t k) { return rets.get<ffi::AnyBuffer>(k).value()->template typed_data<T>(); };
  parallel_members(pool, B, [&](int64_t b) {
    const T* Q = fin(1) + 4 * N * b;
    const int32_t rebuilt = iin(2)[b];
    const int32_t *oi = iin(3) + 2 * P * b, *ni = iin(4) + 2 * P * b, *ow = iin(5) + 2 * C * b, *nw = iin(6) + 2 * C * b;
    const T* gref = fin(7) + 3 * NS * b;
    const T *gsx = fin(8) + P * b, *gsy = fin(9) + P * b, *gsz = fin(10) + P * b;
    const T *gwx = fin(11) + C * b, *gwy = fin(12) + C * b, *gwz = fin(13) + C * b;
    T *gX = fout(0) + 3 * N * b, *gQ = fout(1) + 4 * N * b, *gR = fout(2) + 3 * NS * b;
    T *osx = fout(3) + P * b, *osy = fout(4) + P * b, *osz = fout(5) + P * b;
    T *owx = fout(6) + C * b, *owy = fout(7) + C * b, *owz = fout(8) + C * b;
    std::fill(gX, gX + 3 * N, T(0));
    std::fill(gQ, gQ + 4 * N, T(0));
    if (!rebuilt) {
      std::copy(gref, gref + 3 * NS, gR);
      std::copy(gsx, gsx + P, osx); std::copy(gsy, gsy + P, osy); std::copy(gsz, gsz + P, osz);
      std::copy(gwx, gwx + C, owx); std::copy(gwy, gwy + C, owy); std::copy(gwz, gwz + C, owz);
      return;
    }
    std::fill(gR, gR + 3 * NS, T(0));
    // reference = X_b + R(q_b) off_s
    for (int64_t body = 0; body < N; ++body) {
      T G[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
      for (int64_t s = 0; s < S; ++s) {
        const double* o = &cfg.offsets[3 * s];
        for (int c = 0; c < 3; ++c) {
          T g = gref[c * NS + body * S + s];
          gX[3 * body + c] += g;
          G[3 * c] += g * T(o[0]); G[3 * c + 1] += g * T(o[1]); G[3 * c + 2] += g * T(o[2]);
        }
      }
      to_matrix_vjp(Q + 4 * body, G, gQ + 4 * body);
    }
    std::vector<uint64_t> ko(std::max(P, C)), kn(std::max(P, C));
    std::vector<int64_t> pos(std::max(P, C));
    for (int64_t k = 0; k < P; ++k) { ko[k] = pair_key(oi[k], oi[P + k], N, S); kn[k] = pair_key(ni[k], ni[P + k], N, S); }
    key_map(ko.data(), P, kn.data(), P, pos.data());
    std::fill(osx, osx + P, T(0)); std::fill(osy, osy + P, T(0)); std::fill(osz, osz + P, T(0));
    for (int64_t k = 0; k < P; ++k)
      if (pos[k] >= 0) { osx[pos[k]] += gsx[k]; osy[pos[k]] += gsy[k]; osz[pos[k]] += gsz[k]; }
    if (W == 0) {
      std::copy(gwx, gwx + C, owx); std::copy(gwy, gwy + C, owy); std::copy(gwz, gwz + C, owz);
      return;
    }
    for (int64_t k = 0; k < C; ++k) {
      ko[k] = wall_key(ow[k], ow[C + k], NS, S, Wk);
      kn[k] = wall_key(nw[k], nw[C + k], NS, S, Wk);
    }
    key_map(ko.data(), C, kn.data(), C, pos.data());
    std::fill(owx, owx + C, T(0)); std::fill(owy, owy + C, T(0)); std::fill(owz, owz + C, T(0));
    for (int64_t k = 0; k < C; ++k)
      if (pos[k] >= 0) { owx[pos[k]] += gwx[k]; owy[pos[k]] += gwy[k]; owz[pos[k]] += gwz[k]; }
  });
  return ffi::Error::Success();
}

#define DISPATCH(fn)                                                                                        \
  Config cfg = read_config(S, offsets, radii, wall_points, wall_normals, period, bounding, skin, fraction);  \
  auto dtype = args.get<ffi::AnyBuffer>(0).value().element_type();                                         \
  if (dtype == ffi::DataType::F32) return fn<float>(pool, cfg, args, rets);                                 \
  if (dtype == ffi::DataType::F64) return fn<double>(pool, cfg, args, rets);                                \
  return ffi::Error::InvalidArgument("dem_neighbours: float32 or float64 only");

ffi::Error NeighboursForward(ffi::ThreadPool pool, ffi::RemainingArgs args, ffi::RemainingRets rets, int64_t S,
                             ffi::Span<const double> offsets, ffi::Span<const double> radii,
                             ffi::Span<const double> wall_points, ffi::Span<const double> wall_normals,
                             ffi::Span<const double> period, double bounding, double skin, double fraction) {
  DISPATCH(forward_typed)
}

ffi::Error NeighboursBackward(ffi::ThreadPool pool, ffi::RemainingArgs args, ffi::RemainingRets rets, int64_t S,
                              ffi::Span<const double> offsets, ffi::Span<const double> radii,
                              ffi::Span<const double> wall_points, ffi::Span<const double> wall_normals,
                              ffi::Span<const double> period, double bounding, double skin, double fraction) {
  DISPATCH(backward_typed)
}

}  // namespace

#define NEIGHBOUR_BINDING \
  IBMDEM_SHAPE_BINDING.Attr<double>("bounding").Attr<double>("skin").Attr<double>("fraction")

XLA_FFI_DEFINE_HANDLER_SYMBOL(IbmdemDemNeighboursFwd, NeighboursForward, NEIGHBOUR_BINDING);
XLA_FFI_DEFINE_HANDLER_SYMBOL(IbmdemDemNeighboursBwd, NeighboursBackward, NEIGHBOUR_BINDING);
