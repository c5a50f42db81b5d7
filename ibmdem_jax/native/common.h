// Shared helpers of the native kernels: 3-vectors, quaternion rotation matrices, periodic images,
// and the member loop over XLA's intra-op thread pool.
#pragma once

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>

#include "xla/ffi/api/ffi.h"

namespace ibmdem {

namespace ffi = xla::ffi;

template <typename T>
struct V {
  T x, y, z;
};
template <typename T> inline V<T> operator+(V<T> a, V<T> b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
template <typename T> inline V<T> operator-(V<T> a, V<T> b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
template <typename T> inline V<T> operator-(V<T> a) { return {-a.x, -a.y, -a.z}; }
template <typename T> inline V<T> operator*(V<T> a, T s) { return {a.x * s, a.y * s, a.z * s}; }
template <typename T> inline T dot(V<T> a, V<T> b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
template <typename T> inline V<T> cross(V<T> a, V<T> b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
template <typename T> inline T norm(V<T> a) {
  T s = dot(a, a);
  return s > T(0) ? std::sqrt(s) : T(0);
}
template <typename T> inline V<T> load3(const T* p, int64_t k) { return {p[3 * k], p[3 * k + 1], p[3 * k + 2]}; }
template <typename T> inline void add3(T* p, int64_t k, V<T> v) { p[3 * k] += v.x; p[3 * k + 1] += v.y; p[3 * k + 2] += v.z; }
template <typename T> inline V<T> soa(const T* x, const T* y, const T* z, int64_t k) { return {x[k], y[k], z[k]}; }

template <typename T>
inline T wrap(T c, double L) {
  if (L > 0) { T Lt = T(L); return c - Lt * std::nearbyint(c / Lt); }
  return c;
}

// Rotation matrix R(q) (body -> lab), row-major, as quaternion.to_matrix.
template <typename T>
inline void to_matrix(const T* q, T R[9]) {
  T w = q[0], x = q[1], y = q[2], z = q[3];
  R[0] = 1 - 2 * (y * y + z * z); R[1] = 2 * (x * y - w * z); R[2] = 2 * (x * z + w * y);
  R[3] = 2 * (x * y + w * z); R[4] = 1 - 2 * (x * x + z * z); R[5] = 2 * (y * z - w * x);
  R[6] = 2 * (x * z - w * y); R[7] = 2 * (y * z + w * x); R[8] = 1 - 2 * (x * x + y * y);
}

// dL/dq from dL/dR (row-major 9) for R = to_matrix(q)
template <typename T>
inline void to_matrix_vjp(const T* q, const T G[9], T gq[4]) {
  T w = q[0], x = q[1], y = q[2], z = q[3];
  gq[0] = 2 * (-z * G[1] + y * G[2] + z * G[3] - x * G[5] - y * G[6] + x * G[7]);
  gq[1] = 2 * (y * G[1] + z * G[2] + y * G[3] - 2 * x * G[4] - w * G[5] + z * G[6] + w * G[7] - 2 * x * G[8]);
  gq[2] = 2 * (-2 * y * G[0] + x * G[1] + w * G[2] + x * G[3] + z * G[5] - w * G[6] + z * G[7] - 2 * y * G[8]);
  gq[3] = 2 * (-2 * z * G[0] - w * G[1] + x * G[2] + w * G[3] - 2 * z * G[4] + y * G[5] + x * G[6] + y * G[7]);
}

// Run fn(b) for b in [0, B) on the intra-op pool; the calling thread takes items too and returns
// when every item is done. It never waits for a scheduled task to *start*: with several virtual
// devices every pool thread may be inside a kernel like this one, and a task that starts after all
// items are claimed just returns (its shared counters are heap-allocated, so it may outlive the
// call; it calls fn only for an item it claimed, which the caller waits for).
template <typename F>
void parallel_members(ffi::ThreadPool& pool, int64_t B, F&& fn) {
  int64_t workers = std::min<int64_t>(B, std::max<int64_t>(1, pool.num_threads()));
  if (workers <= 1) { for (int64_t b = 0; b < B; ++b) fn(b); return; }
  struct Shared {
    std::atomic<int64_t> next{0}, done{0};
    std::mutex mu;
    std::condition_variable cv;
  };
  auto sh = std::make_shared<Shared>();
  auto* f = &fn;
  auto work = [sh, f, B]() {
    for (int64_t b; (b = sh->next.fetch_add(1)) < B;) {
      (*f)(b);
      if (sh->done.fetch_add(1) + 1 == B) {
        std::lock_guard<std::mutex> lk(sh->mu);
        sh->cv.notify_all();
      }
    }
  };
  for (int64_t t = 0; t < workers - 1; ++t) pool.Schedule([work]() { work(); });
  work();
  std::unique_lock<std::mutex> lk(sh->mu);
  sh->cv.wait(lk, [&] { return sh->done.load() == B; });
}

}  // namespace ibmdem

// The FFI binding every DEM kernel shares: XLA's thread pool, the buffers, and the clump shape,
// the walls and the periodic box as attributes (ibmdem_jax/dem/native_kernels.py, _attributes).
#define IBMDEM_SHAPE_BINDING                        \
  ffi::Ffi::Bind()                                  \
      .Ctx<ffi::ThreadPool>()                       \
      .RemainingArgs()                              \
      .RemainingRets()                              \
      .Attr<int64_t>("spheres")                     \
      .Attr<ffi::Span<const double>>("offsets")     \
      .Attr<ffi::Span<const double>>("radii")       \
      .Attr<ffi::Span<const double>>("wall_points") \
      .Attr<ffi::Span<const double>>("wall_normals") \
      .Attr<ffi::Span<const double>>("period")
