// Y = A X for a sparse CSR matrix A (float32 values) and a dense row-major X, in X's own dtype
// (float32 or bfloat16), accumulated in float32 row by row in the order of A's entries: the same
// arithmetic as torch's CSR product on float32 (so the same bits; ddmp/accel/propagation.py checks that
// before using it), and for bfloat16 the same as converting X to float32, multiplying and
// rounding back, without the two conversion passes. Rows run in parallel on torch's threads.
#include <ATen/Parallel.h>
#include <ATen/core/Tensor.h>
#include <ATen/ops/empty_like.h>
#include <torch/library.h>

#include <algorithm>
#include <cstdint>
#include <vector>

#include "bf16.h"

namespace {

template <typename T, typename Load, typename Store>
void csr_rows(const int64_t* crow, const int64_t* col, const float* val, const T* x, T* y, int64_t n, int64_t c,
              Load load, Store store) {
  at::parallel_for(0, n, 64, [&](int64_t begin, int64_t end) {
    std::vector<float> row(c);
    float* acc = row.data();
    for (int64_t i = begin; i < end; ++i) {
      std::fill(acc, acc + c, 0.f);
      for (int64_t p = crow[i]; p < crow[i + 1]; ++p) {
        const float w = val[p];
        const T* xj = x + col[p] * c;
#pragma omp simd
        for (int64_t k = 0; k < c; ++k) acc[k] += w * load(xj[k]);
      }
      T* yi = y + i * c;
#pragma omp simd
      for (int64_t k = 0; k < c; ++k) yi[k] = store(acc[k]);
    }
  });
}

at::Tensor csr_spmm(const at::Tensor& crow, const at::Tensor& col, const at::Tensor& val, const at::Tensor& x_) {
  TORCH_CHECK(crow.scalar_type() == at::kLong && col.scalar_type() == at::kLong, "csr_spmm: int64 indices");
  TORCH_CHECK(val.scalar_type() == at::kFloat && x_.dim() == 2, "csr_spmm: float32 values, a 2-d X");
  TORCH_CHECK(crow.is_contiguous() && col.is_contiguous() && val.is_contiguous(), "csr_spmm: contiguous A");
  const at::Tensor x = x_.contiguous();
  at::Tensor y = at::empty_like(x);
  const int64_t n = crow.size(0) - 1, c = x.size(1);
  if (x.scalar_type() == at::kFloat) {
    csr_rows<float>(crow.data_ptr<int64_t>(), col.data_ptr<int64_t>(), val.data_ptr<float>(), x.data_ptr<float>(),
                    y.data_ptr<float>(), n, c, [](float v) { return v; }, [](float v) { return v; });
  } else {
    TORCH_CHECK(x.scalar_type() == at::kBFloat16, "csr_spmm: X in float32 or bfloat16");
    csr_rows<uint16_t>(crow.data_ptr<int64_t>(), col.data_ptr<int64_t>(), val.data_ptr<float>(),
                       static_cast<const uint16_t*>(x.data_ptr()), static_cast<uint16_t*>(y.data_ptr()), n, c,
                       [](uint16_t h) { return ddmp_bf16::to_float(h); },
                       [](float f) { return ddmp_bf16::from_float(f); });
  }
  return y;
}

}  // namespace

TORCH_LIBRARY(ddmp, m) { m.def("csr_spmm(Tensor crow, Tensor col, Tensor val, Tensor x) -> Tensor", &csr_spmm); }
