//! f32 kernels of a 2D convolution's two gradients on contiguous NCHW slices: im2col columns of
//! a few images at a time, one GEMM per chunk (the `gemm` crate burn Flex itself uses), col2im
//! for the input gradient.

use rayon::prelude::*;

/// The shapes of one convolution (dilation 1, one group).
#[derive(Debug, Clone, Copy)]
pub struct ConvGeometry {
    pub batch: usize,
    pub c_in: usize,
    pub in_hw: [usize; 2],
    pub c_out: usize,
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    /// Padding before the first row and column (the end padding only decides `out_hw`).
    pub pad: [usize; 2],
    pub out_hw: [usize; 2],
}

impl ConvGeometry {
    /// Rows of the columns matrix: C_in * kh * kw.
    fn taps(&self) -> usize {
        self.c_in * self.kernel[0] * self.kernel[1]
    }

    fn out_len(&self) -> usize {
        self.out_hw[0] * self.out_hw[1]
    }

    /// Images per GEMM: enough output positions (about 2048) to keep the GEMM's inner dimension
    /// long on small maps, few enough to keep the columns in cache-sized pieces, and at least one
    /// chunk per thread of the pool.
    fn chunk(&self) -> usize {
        let per_thread = self.batch.div_ceil(rayon::current_num_threads());
        (2048 / self.out_len()).clamp(1, per_thread.max(1))
    }

    /// Output columns `ox` whose input column `stride * ox + kx - pad` lies inside the image.
    fn valid(&self, axis: usize, k: usize) -> std::ops::Range<usize> {
        let (s, p, n, out) = (
            self.stride[axis],
            self.pad[axis],
            self.in_hw[axis],
            self.out_hw[axis],
        );
        // first o with s*o + k >= p, and first o with s*o + k >= p + n
        let first = p.saturating_sub(k).div_ceil(s);
        let end = (p + n).saturating_sub(k).div_ceil(s);
        first.min(out)..end.min(out).max(first.min(out))
    }
}

/// dst (m x n) = lhs (m x k) @ rhs (k x n) [+ dst when `accumulate`]; each matrix is a slice with
/// its (row stride, column stride).
#[allow(clippy::too_many_arguments)]
fn matmul(
    dst: &mut [f32],
    dst_strides: [usize; 2],
    lhs: &[f32],
    lhs_strides: [usize; 2],
    rhs: &[f32],
    rhs_strides: [usize; 2],
    [m, n, k]: [usize; 3],
    accumulate: bool,
) {
    let last = |[rs, cs]: [usize; 2], rows: usize, cols: usize| (rows - 1) * rs + (cols - 1) * cs;
    if m == 0 || n == 0 {
        return;
    }
    assert!(last(dst_strides, m, n) < dst.len(), "matmul: dst too short");
    if k == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return;
    }
    assert!(last(lhs_strides, m, k) < lhs.len(), "matmul: lhs too short");
    assert!(last(rhs_strides, k, n) < rhs.len(), "matmul: rhs too short");
    let stride = |s: usize| s as isize;
    // SAFETY: the asserts above keep every element gemm reads (lhs, rhs) and writes (dst) inside
    // its slice; dst is borrowed mutably, so it does not alias lhs or rhs.
    #[allow(unsafe_code)]
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            stride(dst_strides[1]),
            stride(dst_strides[0]),
            accumulate,
            lhs.as_ptr(),
            stride(lhs_strides[1]),
            stride(lhs_strides[0]),
            rhs.as_ptr(),
            stride(rhs_strides[1]),
            stride(rhs_strides[0]),
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Columns of images `first..first + count` of x (B, C, H, W):
/// cols[(c, ky, kx), (j, oy, ox)] = x[first + j, c, s*oy + ky - p, s*ox + kx - p] (0 in the padding).
fn im2col(x: &[f32], g: &ConvGeometry, first: usize, count: usize, cols: &mut [f32]) {
    let [h, w] = g.in_hw;
    let [kh, kw] = g.kernel;
    let [out_h, out_w] = g.out_hw;
    let [s_h, s_w] = g.stride;
    let width = count * g.out_len();
    for c in 0..g.c_in {
        for ky in 0..kh {
            let rows = g.valid(0, ky);
            for kx in 0..kw {
                let xs = g.valid(1, kx);
                let from = (xs.start * s_w + kx).saturating_sub(g.pad[1]);
                let row = &mut cols[((c * kh + ky) * kw + kx) * width..][..width];
                for j in 0..count {
                    let image = &x[((first + j) * g.c_in + c) * h * w..][..h * w];
                    let block = &mut row[j * out_h * out_w..][..out_h * out_w];
                    // rows above and below the image are padding
                    block[..rows.start * out_w].fill(0.0);
                    block[rows.end * out_w..].fill(0.0);
                    for oy in rows.clone() {
                        let src = &image[(s_h * oy + ky - g.pad[0]) * w..][..w];
                        let dst = &mut block[oy * out_w..][..out_w];
                        dst[..xs.start].fill(0.0);
                        dst[xs.end..].fill(0.0);
                        if s_w == 1 {
                            dst[xs.clone()].copy_from_slice(&src[from..from + xs.len()]);
                        } else {
                            for (d, ox) in dst[xs.clone()].iter_mut().zip(0..) {
                                *d = src[from + s_w * ox];
                            }
                        }
                    }
                }
            }
        }
    }
}

/// dx[j, c, s*oy + ky - p, s*ox + kx - p] += cols[(c, ky, kx), (j, oy, ox)] for the chunk's own dx
fn col2im_add(cols: &[f32], g: &ConvGeometry, count: usize, dx: &mut [f32]) {
    let [h, w] = g.in_hw;
    let [kh, kw] = g.kernel;
    let [out_h, out_w] = g.out_hw;
    let [s_h, s_w] = g.stride;
    let width = count * g.out_len();
    for c in 0..g.c_in {
        for ky in 0..kh {
            let rows = g.valid(0, ky);
            for kx in 0..kw {
                let xs = g.valid(1, kx);
                let row = &cols[((c * kh + ky) * kw + kx) * width..][..width];
                for j in 0..count {
                    let image = &mut dx[(j * g.c_in + c) * h * w..][..h * w];
                    for oy in rows.clone() {
                        let iy = s_h * oy + ky - g.pad[0];
                        let dst = &mut image[iy * w..][..w];
                        let src = &row[(j * out_h + oy) * out_w..][..out_w];
                        for ox in xs.clone() {
                            dst[s_w * ox + kx - g.pad[1]] += src[ox];
                        }
                    }
                }
            }
        }
    }
}

/// dY (B, O, Ho, Wo) of images `first..first + count` as (O, count * Ho * Wo).
fn grad_by_channel(dy: &[f32], g: &ConvGeometry, first: usize, count: usize, out: &mut [f32]) {
    let n = g.out_len();
    for o in 0..g.c_out {
        for j in 0..count {
            let src = &dy[((first + j) * g.c_out + o) * n..][..n];
            out[(o * count + j) * n..][..n].copy_from_slice(src);
        }
    }
}

/// y (B, O, Ho, Wo) = W (O, C*kh*kw) @ columns; chunks of images run as parallel tasks.
pub fn forward(x: &[f32], weight: &[f32], g: &ConvGeometry) -> Vec<f32> {
    let (taps, n) = (g.taps(), g.out_len());
    let mut y = vec![0.0; g.batch * g.c_out * n];
    let chunk = g.chunk();
    y.par_chunks_mut(chunk * g.c_out * n)
        .enumerate()
        .for_each(|(index, y)| {
            let (first, count) = (index * chunk, y.len() / (g.c_out * n));
            let width = count * n;
            let mut cols = vec![0.0; taps * width];
            let mut out = vec![0.0; g.c_out * width];
            im2col(x, g, first, count, &mut cols);
            matmul(
                &mut out,
                [width, 1],
                weight,
                [taps, 1],
                &cols,
                [width, 1],
                [g.c_out, width, taps],
                false,
            );
            // (O, count, Ho*Wo) -> (count, O, Ho*Wo)
            for o in 0..g.c_out {
                for j in 0..count {
                    y[(j * g.c_out + o) * n..][..n].copy_from_slice(&out[(o * count + j) * n..][..n]);
                }
            }
        });
    y
}

/// dW (O, C, kh, kw) = sum over images of dY (O, Ho*Wo) @ columns^T (Ho*Wo, C*kh*kw). Each chunk
/// of images is a parallel task; their partial sums are added in chunk order, so the result is
/// the same from run to run (for one thread count: the chunks follow it).
pub fn weight_grad(x: &[f32], dy: &[f32], g: &ConvGeometry) -> Vec<f32> {
    let (taps, n) = (g.taps(), g.out_len());
    let chunk = g.chunk();
    let partials: Vec<Vec<f32>> = (0..g.batch.div_ceil(chunk))
        .into_par_iter()
        .map(|index| {
            let first = index * chunk;
            let count = chunk.min(g.batch - first);
            let width = count * n;
            let mut cols = vec![0.0; taps * width];
            let mut grad = vec![0.0; g.c_out * width];
            let mut dw = vec![0.0; g.c_out * taps];
            im2col(x, g, first, count, &mut cols);
            grad_by_channel(dy, g, first, count, &mut grad);
            // (O, width) @ (width, taps): the columns read transposed
            matmul(
                &mut dw,
                [taps, 1],
                &grad,
                [width, 1],
                &cols,
                [1, width],
                [g.c_out, taps, width],
                false,
            );
            dw
        })
        .collect();
    let mut partials = partials.into_iter();
    let mut dw = partials.next().unwrap_or_else(|| vec![0.0; g.c_out * taps]);
    for partial in partials {
        dw.iter_mut().zip(partial).for_each(|(a, b)| *a += b);
    }
    dw
}

/// dX (B, C, H, W) = col2im of W^T (C*kh*kw, O) @ dY (O, Ho*Wo); chunks of images run as
/// parallel tasks.
pub fn input_grad(weight: &[f32], dy: &[f32], g: &ConvGeometry) -> Vec<f32> {
    let (taps, n) = (g.taps(), g.out_len());
    let image = g.c_in * g.in_hw[0] * g.in_hw[1];
    let mut dx = vec![0.0; g.batch * image];
    let chunk = g.chunk();
    dx.par_chunks_mut(chunk * image)
        .enumerate()
        .for_each(|(index, dx)| {
            let (first, count) = (index * chunk, dx.len() / image);
            let width = count * n;
            let mut cols = vec![0.0; taps * width];
            let mut grad = vec![0.0; g.c_out * width];
            grad_by_channel(dy, g, first, count, &mut grad);
            // (taps, O) @ (O, width): the weight (O, taps) read transposed
            matmul(
                &mut cols,
                [width, 1],
                weight,
                [1, taps],
                &grad,
                [width, 1],
                [taps, width, g.c_out],
                false,
            );
            col2im_add(&cols, g, count, dx);
        });
    dx
}
