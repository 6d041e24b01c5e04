// Batch normalization with batch statistics (training mode) followed by LeakyReLU, as one operator
// each way, for a row-major [n, C] activation in float32 or bfloat16 (weight and bias float32):
//
//   forward   y = LeakyReLU(z),  z = (x - mean) * invstd * w + b,  invstd = 1 / sqrt(var + eps)
//   backward  g' = g * LeakyReLU'(z),  db = sum g',  dw = sum g' xhat,  xhat = (x - mean) * invstd,
//             dx = w * invstd * (g' - db / n - xhat * dw / n)
//
// Each is two passes over the activation (column sums, then the elementwise pass) where torch's
// batch norm and LeakyReLU make four to five, and z is never stored: the backward pass recomputes
// it from x, so only x is kept for it. Column sums are taken over fixed blocks of CHUNK rows, in
// float within a block and in double across blocks, added in order, so the result does not depend
// on the thread count; it is not torch's summation order, so the bits differ from torch's
// (ddmp/accel/fused_norm.py: opt-in).
#include <ATen/Parallel.h>
#include <ATen/core/Tensor.h>
#include <ATen/ops/empty.h>
#include <ATen/ops/empty_like.h>
#include <torch/library.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <tuple>
#include <vector>

#include "bf16.h"

namespace {

constexpr int64_t CHUNK = 256;

inline float load(float v) { return v; }
inline float load(uint16_t h) { return ddmp_bf16::to_float(h); }

template <typename T>
inline T store(float f);
template <>
inline float store<float>(float f) { return f; }
template <>
inline uint16_t store<uint16_t>(float f) { return ddmp_bf16::from_float(f); }

// s1[k] = sum_i a(i, k), s2[k] = sum_i b(i, k) over all rows: float within each block of CHUNK
// rows (what vectorizes), the blocks added in double and in order.
template <typename Terms>
void column_sums(int64_t n, int64_t c, Terms terms, std::vector<double>& s1, std::vector<double>& s2) {
  const int64_t blocks = (n + CHUNK - 1) / CHUNK;
  std::vector<float> part(size_t(2 * blocks * c), 0.f);
  at::parallel_for(0, blocks, 1, [&](int64_t begin, int64_t end) {
    for (int64_t blk = begin; blk < end; ++blk) {
      float* p1 = part.data() + 2 * blk * c;
      float* p2 = p1 + c;
      for (int64_t i = blk * CHUNK; i < std::min(n, (blk + 1) * CHUNK); ++i) terms(i, p1, p2);
    }
  });
  s1.assign(size_t(c), 0.0);
  s2.assign(size_t(c), 0.0);
  for (int64_t blk = 0; blk < blocks; ++blk) {
    const float* p1 = part.data() + 2 * blk * c;
    for (int64_t k = 0; k < c; ++k) {
      s1[k] += p1[k];
      s2[k] += p1[c + k];
    }
  }
}

template <typename T>
void forward(const T* x, const float* w, const float* b, int64_t n, int64_t c, double eps, float slope, T* y,
             float* mean, float* invstd, float* var) {
  // sums of x - x_0 (the first row), so that a mean far from zero does not cancel the variance
  std::vector<float> first(c);
  for (int64_t k = 0; k < c; ++k) first[k] = load(x[k]);
  const float* __restrict x0 = first.data();
  std::vector<double> s1, s2;
  column_sums(
      n, c,
      [=](int64_t i, float* __restrict p1, float* __restrict p2) {
        const T* __restrict xi = x + i * c;
#pragma omp simd
        for (int64_t k = 0; k < c; ++k) {
          const float v = load(xi[k]) - x0[k];
          p1[k] += v;
          p2[k] += v * v;
        }
      },
      s1, s2);
  std::vector<float> scale(c), shift(c);
  for (int64_t k = 0; k < c; ++k) {
    const double d = s1[k] / n, m = x0[k] + d, v = std::max(s2[k] / n - d * d, 0.0);
    mean[k] = float(m);
    var[k] = float(v);
    invstd[k] = float(1.0 / std::sqrt(v + eps));
    scale[k] = invstd[k] * w[k];
    shift[k] = b[k] - mean[k] * scale[k];
  }
  const float* __restrict sc = scale.data();
  const float* __restrict sh = shift.data();
  at::parallel_for(0, n, 64, [=](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const T* __restrict xi = x + i * c;
      T* __restrict yi = y + i * c;
      const float *__restrict a = sc, *__restrict s = sh;
      const float q = slope;
#pragma omp simd
      for (int64_t k = 0; k < c; ++k) {
        const float z = load(xi[k]) * a[k] + s[k];
        yi[k] = store<T>(z > 0.f ? z : z * q);
      }
    }
  });
}

template <typename T>
void backward(const T* g, const T* x, const float* w, const float* b, const float* mean, const float* invstd,
              int64_t n, int64_t c, float slope, T* dx, float* dw, float* db) {
  std::vector<float> scale(c), shift(c);
  for (int64_t k = 0; k < c; ++k) {
    scale[k] = invstd[k] * w[k];
    shift[k] = b[k] - mean[k] * scale[k];  // the forward pass's z, to the bit
  }
  const float* __restrict sc = scale.data();
  const float* __restrict sh = shift.data();
  std::vector<double> s1, s2;
  column_sums(
      n, c,
      [=](int64_t i, float* __restrict p1, float* __restrict p2) {
        const T* __restrict xi = x + i * c;
        const T* __restrict gi = g + i * c;
        // the closure's members as locals, which the vectorizer needs to see as loop-invariant
        const float *__restrict a = sc, *__restrict s = sh, *__restrict m = mean, *__restrict r = invstd;
        const float q = slope;
#pragma omp simd
        for (int64_t k = 0; k < c; ++k) {
          const float v = load(xi[k]), z = v * a[k] + s[k], gk = load(gi[k]);
          const float gp = z > 0.f ? gk : gk * q;
          p1[k] += gp;
          p2[k] += gp * ((v - m[k]) * r[k]);
        }
      },
      s1, s2);
  std::vector<float> m1(c), m2(c);
  for (int64_t k = 0; k < c; ++k) {
    db[k] = float(s1[k]);
    dw[k] = float(s2[k]);
    m1[k] = float(s1[k] / n);
    m2[k] = float(s2[k] / n);
  }
  const float* __restrict a1 = m1.data();
  const float* __restrict a2 = m2.data();
  at::parallel_for(0, n, 64, [=](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const T* __restrict xi = x + i * c;
      const T* __restrict gi = g + i * c;
      T* __restrict di = dx + i * c;
      const float *__restrict a = sc, *__restrict s = sh, *__restrict m = mean, *__restrict r = invstd;
      const float *__restrict u1 = a1, *__restrict u2 = a2;
      const float q = slope;
#pragma omp simd
      for (int64_t k = 0; k < c; ++k) {
        const float v = load(xi[k]), z = v * a[k] + s[k], gk = load(gi[k]);
        const float gp = z > 0.f ? gk : gk * q;
        const float xhat = (v - m[k]) * r[k];
        di[k] = store<T>(a[k] * (gp - u1[k] - xhat * u2[k]));
      }
    }
  });
}

void check(const at::Tensor& x, const at::Tensor& w, const at::Tensor& b) {
  TORCH_CHECK(x.dim() == 2 && x.is_contiguous(), "bn_leaky_relu: a contiguous 2-d activation");
  TORCH_CHECK(x.scalar_type() == at::kFloat || x.scalar_type() == at::kBFloat16,
              "bn_leaky_relu: the activation in float32 or bfloat16");
  TORCH_CHECK(w.scalar_type() == at::kFloat && b.scalar_type() == at::kFloat && w.is_contiguous() &&
                  b.is_contiguous() && w.numel() == x.size(1) && b.numel() == x.size(1),
              "bn_leaky_relu: float32 weight and bias, one per channel");
  TORCH_CHECK(x.size(0) > 0, "bn_leaky_relu: no rows");
}

std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> bn_leaky_relu_forward(const at::Tensor& x,
                                                                                 const at::Tensor& w,
                                                                                 const at::Tensor& b, double eps,
                                                                                 double slope) {
  check(x, w, b);
  const int64_t n = x.size(0), c = x.size(1);
  at::Tensor y = at::empty_like(x);
  at::Tensor mean = at::empty({c}, w.options()), invstd = at::empty({c}, w.options());
  at::Tensor var = at::empty({c}, w.options());
  if (x.scalar_type() == at::kFloat) {
    forward(x.data_ptr<float>(), w.data_ptr<float>(), b.data_ptr<float>(), n, c, eps, float(slope),
            y.data_ptr<float>(), mean.data_ptr<float>(), invstd.data_ptr<float>(), var.data_ptr<float>());
  } else {
    forward(static_cast<const uint16_t*>(x.data_ptr()), w.data_ptr<float>(), b.data_ptr<float>(), n, c, eps,
            float(slope), static_cast<uint16_t*>(y.data_ptr()), mean.data_ptr<float>(), invstd.data_ptr<float>(),
            var.data_ptr<float>());
  }
  return {y, mean, invstd, var};
}

std::tuple<at::Tensor, at::Tensor, at::Tensor> bn_leaky_relu_backward(const at::Tensor& g, const at::Tensor& x,
                                                                      const at::Tensor& w, const at::Tensor& b,
                                                                      const at::Tensor& mean, const at::Tensor& invstd,
                                                                      double slope) {
  check(x, w, b);
  TORCH_CHECK(g.sizes() == x.sizes() && g.scalar_type() == x.scalar_type() && g.is_contiguous(),
              "bn_leaky_relu: the gradient with the activation's shape and dtype");
  const int64_t n = x.size(0), c = x.size(1);
  at::Tensor dx = at::empty_like(x), dw = at::empty({c}, w.options()), db = at::empty({c}, w.options());
  if (x.scalar_type() == at::kFloat) {
    backward(g.data_ptr<float>(), x.data_ptr<float>(), w.data_ptr<float>(), b.data_ptr<float>(),
             mean.data_ptr<float>(), invstd.data_ptr<float>(), n, c, float(slope), dx.data_ptr<float>(),
             dw.data_ptr<float>(), db.data_ptr<float>());
  } else {
    backward(static_cast<const uint16_t*>(g.data_ptr()), static_cast<const uint16_t*>(x.data_ptr()),
             w.data_ptr<float>(), b.data_ptr<float>(), mean.data_ptr<float>(), invstd.data_ptr<float>(), n, c,
             float(slope), static_cast<uint16_t*>(dx.data_ptr()), dw.data_ptr<float>(), db.data_ptr<float>());
  }
  return {dx, dw, db};
}

}  // namespace

TORCH_LIBRARY(ddmp_norm, m) {
  m.def("forward(Tensor x, Tensor weight, Tensor bias, float eps, float slope) -> (Tensor, Tensor, Tensor, Tensor)",
        &bn_leaky_relu_forward);
  m.def("backward(Tensor g, Tensor x, Tensor weight, Tensor bias, Tensor mean, Tensor invstd, float slope)"
        " -> (Tensor, Tensor, Tensor)",
        &bn_leaky_relu_backward);
}
