//! CPU kernels of the ConvNet trunk, on plain `f32` slices in NCHW order, one image at a time:
//! convolution as im2col + GEMM (forward, weight gradient and input gradient as GEMMs, col2im
//! back), a fused bias + ReLU + inverted-dropout epilogue whose backward needs only the
//! layer's output, 3×3 max-pooling with its argmax, and counter-based dropout masks.
//!
//! The GEMMs are the `gemm` crate's (the one burn's CPU backend uses), called single-threaded:
//! parallelism is across images (see [`super::trunk`]), so that each image's arithmetic, and
//! therefore every result bit, is the same whatever the thread count.
//!
//! Dropout masks are a pure function of (key, layer, element index), hashed with the
//! SplitMix64 finaliser: no random stream is consumed per element, the mask of an element does
//! not depend on which thread computes it, and the backward pass can tell a kept element from a
//! dropped one by its output alone (a kept element's output is `scale · max(z, 0)`).

/// Geometry of one 2-D convolution (square kernel, equal stride and padding on both axes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeom {
    pub c_in: usize,
    pub c_out: usize,
    pub h: usize,
    pub w: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
}

impl ConvGeom {
    pub fn h_out(&self) -> usize {
        (self.h + 2 * self.pad - self.k) / self.stride + 1
    }
    pub fn w_out(&self) -> usize {
        (self.w + 2 * self.pad - self.k) / self.stride + 1
    }
    /// Output positions per channel.
    pub fn p(&self) -> usize {
        self.h_out() * self.w_out()
    }
    /// Rows of the im2col matrix (= weight columns): c_in · k · k.
    pub fn kdim(&self) -> usize {
        self.c_in * self.k * self.k
    }
    pub fn in_len(&self) -> usize {
        self.c_in * self.h * self.w
    }
    pub fn out_len(&self) -> usize {
        self.c_out * self.p()
    }
}

/// `dst (m×n, row-major) = [dst +] A·B`, with A (m×k) and B (k×n) given by row and column strides.
/// Bounds are checked before the unsafe call.
#[allow(clippy::too_many_arguments)]
fn gemm(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    accumulate: bool,
    a: &[f32],
    a_rs: usize,
    a_cs: usize,
    b: &[f32],
    b_rs: usize,
    b_cs: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(dst.len() >= m * n, "gemm: destination too small");
    if k == 0 {
        if !accumulate {
            dst[..m * n].iter_mut().for_each(|v| *v = 0.0);
        }
        return;
    }
    assert!(
        (m - 1) * a_rs + (k - 1) * a_cs < a.len(),
        "gemm: lhs too small"
    );
    assert!(
        (k - 1) * b_rs + (n - 1) * b_cs < b.len(),
        "gemm: rhs too small"
    );
    // SAFETY: every index the call reads or writes is within the slices (asserted above), and
    // `dst` does not alias `a` or `b` (a `&mut` and two `&` borrows).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// The im2col matrix of one image: `col[(c·k + i)·k + j][oh·w_out + ow] = x[c][oh·s + i − pad][ow·s + j − pad]`
/// (0 outside the image), row r at `col[r·ld ..]` (`ld ≥ p`: several images side by side).
pub fn im2col(g: &ConvGeom, x: &[f32], col: &mut [f32], ld: usize) {
    if g.stride > 1 {
        return im2col_strided(g, x, col, ld);
    }
    let (ho, wo, p) = (g.h_out(), g.w_out(), g.p());
    debug_assert_eq!(x.len(), g.in_len());
    for c in 0..g.c_in {
        let xc = &x[c * g.h * g.w..(c + 1) * g.h * g.w];
        for i in 0..g.k {
            for j in 0..g.k {
                let row = &mut col[((c * g.k + i) * g.k + j) * ld..][..p];
                let (lo, hi) = valid_range(j, g.pad, g.stride, g.w, wo);
                for oh in 0..ho {
                    let ih = (oh * g.stride + i) as isize - g.pad as isize;
                    if ih < 0 || ih >= g.h as isize {
                        row[oh * wo..(oh + 1) * wo]
                            .iter_mut()
                            .for_each(|v| *v = 0.0);
                        continue;
                    }
                    let ih = ih as usize;
                    if g.stride == 1 && hi > lo {
                        // The row's run is contiguous in the image; copy it before zeroing the
                        // edges, because `copy_run` may write past it (see there).
                        let start = c * g.h * g.w + ih * g.w + lo + j - g.pad;
                        copy_run(row, oh * wo + lo, x, start, hi - lo);
                    }
                    let out = &mut row[oh * wo..(oh + 1) * wo];
                    out[..lo].iter_mut().for_each(|v| *v = 0.0);
                    out[hi.max(lo)..].iter_mut().for_each(|v| *v = 0.0);
                    if g.stride != 1 {
                        let xr = &xc[ih * g.w..][..g.w];
                        for (ow, o) in out.iter_mut().enumerate().take(hi).skip(lo) {
                            *o = xr[ow * g.stride + j - g.pad];
                        }
                    }
                }
            }
        }
    }
}

/// [`im2col`] for a stride `s` > 1 (conv1's 2): the image's columns are first split by phase,
/// `phases[(c·h + r)·s + φ][m] = x[c][r][m·s + φ]` (each phase row padded to `⌈w/s⌉`), so that
/// each run of an output row, `x[c][r][ow·s + j − pad]` for `ow` in `lo..hi`, is a contiguous
/// run of phase `(j − pad) mod s` and is copied by [`copy_run`] instead of gathered one by one.
fn im2col_strided(g: &ConvGeom, x: &[f32], col: &mut [f32], ld: usize) {
    let (ho, wo, p, s) = (g.h_out(), g.w_out(), g.p(), g.stride);
    debug_assert_eq!(x.len(), g.in_len());
    let pw = g.w.div_ceil(s);
    let mut phases = vec![0f32; g.c_in * g.h * s * pw];
    for (r, xr) in x.chunks_exact(g.w).enumerate() {
        for (m, v) in xr.iter().enumerate() {
            phases[(r * s + m % s) * pw + m / s] = *v;
        }
    }
    for c in 0..g.c_in {
        for i in 0..g.k {
            for j in 0..g.k {
                let row = &mut col[((c * g.k + i) * g.k + j) * ld..][..p];
                let (lo, hi) = valid_range(j, g.pad, s, g.w, wo);
                // j − pad = q·s + φ with 0 ≤ φ < s: input column ow·s + j − pad is element
                // ow + q of phase φ (ow + q ≥ 0 for ow ≥ lo).
                let shift = j as isize - g.pad as isize;
                let (q, phase) = (
                    shift.div_euclid(s as isize),
                    shift.rem_euclid(s as isize) as usize,
                );
                for oh in 0..ho {
                    let ih = (oh * s + i) as isize - g.pad as isize;
                    if ih < 0 || ih >= g.h as isize || hi <= lo {
                        row[oh * wo..(oh + 1) * wo]
                            .iter_mut()
                            .for_each(|v| *v = 0.0);
                        continue;
                    }
                    let prow = ((c * g.h + ih as usize) * s + phase) * pw;
                    let start = (prow as isize + lo as isize + q) as usize;
                    copy_run(row, oh * wo + lo, &phases, start, hi - lo);
                    let out = &mut row[oh * wo..(oh + 1) * wo];
                    out[..lo].iter_mut().for_each(|v| *v = 0.0);
                    out[hi..].iter_mut().for_each(|v| *v = 0.0);
                }
            }
        }
    }
}

/// `dst[d0 .. d0 + len] = src[s0 .. s0 + len]` in fixed blocks of 16 floats, which compile to
/// vector moves instead of a `memmove` call per run (the runs of a 3×3 convolution's im2col are
/// 7–11 floats long). A block may also write `dst` past `d0 + len` (never past its end): the
/// caller must write that part afterwards.
#[inline(always)]
fn copy_run(dst: &mut [f32], d0: usize, src: &[f32], s0: usize, len: usize) {
    const B: usize = 16;
    let mut k = 0;
    while k < len {
        if d0 + k + B <= dst.len() && s0 + k + B <= src.len() {
            let d: &mut [f32; B] = (&mut dst[d0 + k..d0 + k + B]).try_into().unwrap();
            let s: &[f32; B] = (&src[s0 + k..s0 + k + B]).try_into().unwrap();
            *d = *s;
            k += B;
        } else {
            dst[d0 + k..d0 + len].copy_from_slice(&src[s0 + k..s0 + len]);
            return;
        }
    }
}

/// `dx += col2im(dcol)`: the adjoint of [`im2col`] (row r of `dcol` at `dcol[r·ld ..]`).
pub fn col2im_add(g: &ConvGeom, dcol: &[f32], ld: usize, dx: &mut [f32]) {
    let (ho, wo, p) = (g.h_out(), g.w_out(), g.p());
    debug_assert_eq!(dx.len(), g.in_len());
    for c in 0..g.c_in {
        let dxc = &mut dx[c * g.h * g.w..(c + 1) * g.h * g.w];
        for i in 0..g.k {
            for j in 0..g.k {
                let row = &dcol[((c * g.k + i) * g.k + j) * ld..][..p];
                let (lo, hi) = valid_range(j, g.pad, g.stride, g.w, wo);
                for oh in 0..ho {
                    let ih = (oh * g.stride + i) as isize - g.pad as isize;
                    if ih < 0 || ih >= g.h as isize {
                        continue;
                    }
                    let dr = &mut dxc[ih as usize * g.w..][..g.w];
                    let src = &row[oh * wo..(oh + 1) * wo];
                    if g.stride == 1 {
                        if hi > lo {
                            add_run(&mut dr[lo + j - g.pad..hi + j - g.pad], &src[lo..hi]);
                        }
                    } else {
                        for ow in lo..hi {
                            dr[ow * g.stride + j - g.pad] += src[ow];
                        }
                    }
                }
            }
        }
    }
}

/// `dst[q] += src[q]`: a stride-1 run of col2im, one addition per element as in the strided
/// loop (so the same bits), without its index arithmetic and bounds checks.
#[inline(always)]
fn add_run(dst: &mut [f32], src: &[f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d += *s;
    }
}

/// Output columns `lo..hi` whose input column `ow·s + j − pad` lies inside `0..w`.
fn valid_range(j: usize, pad: usize, s: usize, w: usize, wo: usize) -> (usize, usize) {
    let lo = if j >= pad { 0 } else { (pad - j).div_ceil(s) };
    // ow·s + j − pad ≤ w − 1  ⇔  ow ≤ (w − 1 + pad − j) / s
    let hi = if w + pad > j {
        ((w - 1 + pad - j) / s + 1).min(wo)
    } else {
        0
    };
    (lo.min(hi), hi)
}

/// Inverted dropout of one layer: keep with probability 1 − p, scale kept values by 1/(1 − p).
#[derive(Clone, Copy, Debug)]
pub struct Dropout {
    pub key: u64,
    /// Drop threshold on a 32-bit hash: drop when `hash < threshold` (0: keep everything).
    pub threshold: u64,
    pub scale: f32,
}

impl Dropout {
    /// Dropout with probability `p` keyed by `key` (for one step; layers and elements are mixed in).
    pub fn new(p: f64, key: u64) -> Self {
        Self {
            key,
            threshold: (p * 4_294_967_296.0) as u64,
            scale: (1.0 / (1.0 - p)) as f32,
        }
    }
    /// No dropout.
    pub fn none() -> Self {
        Self {
            key: 0,
            threshold: 0,
            scale: 1.0,
        }
    }
    pub fn is_none(&self) -> bool {
        self.threshold == 0
    }
    /// Whether element `index` of layer `layer` is kept.
    #[inline]
    pub fn keeps(&self, layer: u64, index: u64) -> bool {
        (mask_hash(self.key, layer, index) as u64) >= self.threshold
    }
    /// The mask value (0 or `scale`) of element `index` of `layer`.
    #[inline]
    pub fn factor(&self, layer: u64, index: u64) -> f32 {
        if self.is_none() || self.keeps(layer, index) {
            self.scale
        } else {
            0.0
        }
    }
}

/// Define `fn $name` over slices whose loop is compiled three times: for AVX-512, for AVX2 and
/// for the baseline, and dispatched on what this CPU has. The loops are elementwise and use no
/// fused or reassociated arithmetic, so every path gives the same bits (checked in the tests);
/// only the vector width differs.
macro_rules! simd_kernel {
    ($(#[$m:meta])* pub fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$m])*
        pub fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn portable($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
                unsafe fn v4($($arg: $ty),*) {
                    portable($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn v3($($arg: $ty),*) {
                    portable($($arg),*)
                }
                let widest = simd_level_cap();
                if widest >= 4 && std::arch::is_x86_feature_detected!("avx512dq") {
                    // SAFETY: the CPU has the features `v4` is compiled for.
                    return unsafe { v4($($arg),*) };
                }
                if widest >= 3 && std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: as above, for `v3`.
                    return unsafe { v3($($arg),*) };
                }
            }
            portable($($arg),*)
        }
    };
}

#[cfg(test)]
thread_local! {
    /// The widest path the kernels may take on this thread (4: AVX-512, 3: AVX2, else the
    /// baseline), so that a test can run each path and compare.
    static SIMD_CAP: std::cell::Cell<u8> = const { std::cell::Cell::new(4) };
}

#[inline(always)]
fn simd_level_cap() -> u8 {
    #[cfg(test)]
    return SIMD_CAP.with(|c| c.get());
    #[cfg(not(test))]
    4
}

simd_kernel! {
    /// `v[q] ← v[q] · scale` where element `base + q` of `layer` is kept, else 0: inverted
    /// dropout of a run of elements, the same arithmetic as [`Dropout::factor`] for each (the
    /// hash is integer arithmetic). `v` must hold non-negative finite values (ReLU outputs), for
    /// which `x · 0 = 0`.
    pub fn apply_mask(drop: &Dropout, layer: u64, base: u64, v: &mut [f32]) {
        if drop.is_none() {
            return;
        }
        for (q, x) in v.iter_mut().enumerate() {
            *x = if drop.keeps(layer, base + q as u64) {
                *x * drop.scale
            } else {
                0.0
            };
        }
    }
}

simd_kernel! {
    /// The forward epilogue of one channel of one image: `dst[q] = mask · max(src[q] + b, 0)`,
    /// the mask of element `base + q` of `layer` under `drop`.
    pub fn bias_relu_mask(
        src: &[f32],
        b: f32,
        dst: &mut [f32],
        drop: &Dropout,
        layer: u64,
        base: u64,
    ) {
        if drop.is_none() {
            for (d, v) in dst.iter_mut().zip(src) {
                *d = (*v + b).max(0.0);
            }
            return;
        }
        for (q, (d, v)) in dst.iter_mut().zip(src).enumerate() {
            let z = (*v + b).max(0.0);
            *d = if drop.keeps(layer, base + q as u64) {
                z * drop.scale
            } else {
                0.0
            };
        }
    }
}

/// 32 well-mixed bits of (key, layer, index): SplitMix64's finaliser of a bijective combination.
#[inline]
pub fn mask_hash(key: u64, layer: u64, index: u64) -> u32 {
    let mut z =
        key ^ layer.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 32) as u32
}

/// The first `len` values of `buf`, as scratch that the caller overwrites in full before reading
/// it: `buf` is grown (zero-filled) only when it is too short, so that a buffer reused from call
/// to call is not zeroed again (zeroing the im2col matrices was 5 to 8 % of a step's time).
fn scratch_of(buf: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    &mut buf[..len]
}

/// Forward of conv + bias + ReLU (+ dropout) for a group of images side by side in one GEMM:
/// `outs[i] = mask ⊙ relu(W·im2col(xs[i]) + b)`. `first_image` is the batch index of `xs[0]`:
/// element q of image i has the mask index `(first_image + i)·out_len + q` in `layer`.
/// `col` is scratch, grown as needed and never read before it is written (it may hold anything);
/// on return its first `kdim · n·p` values are the group's im2col matrix (what
/// [`conv_backward_cols`] takes).
#[allow(clippy::too_many_arguments)]
pub fn conv_relu_forward(
    g: &ConvGeom,
    xs: &[&[f32]],
    weight: &[f32],
    bias: &[f32],
    drop: &Dropout,
    layer: u64,
    first_image: usize,
    col: &mut Vec<f32>,
    outs: &mut [Vec<f32>],
) {
    let (p, kd, n) = (g.p(), g.kdim(), xs.len());
    let ld = n * p;
    let (cols, res) = scratch_of(col, kd * ld + g.c_out * ld).split_at_mut(kd * ld);
    for (i, x) in xs.iter().enumerate() {
        im2col(g, x, &mut cols[i * p..], ld);
    }
    gemm(g.c_out, ld, kd, res, false, weight, kd, 1, cols, ld, 1);
    for (i, out) in outs.iter_mut().enumerate() {
        out.resize(g.out_len(), 0.0);
        let first = ((first_image + i) * g.out_len()) as u64;
        for co in 0..g.c_out {
            let src = &res[co * ld + i * p..][..p];
            let dst = &mut out[co * p..(co + 1) * p];
            bias_relu_mask(src, bias[co], dst, drop, layer, first + (co * p) as u64);
        }
    }
}

simd_kernel! {
    /// Turn the gradient of a layer's output into that of its pre-activation, in place:
    /// `d ← d · scale` where the output is positive (kept and active), else 0.
    pub fn relu_dropout_backward(out: &[f32], d: &mut [f32], scale: f32) {
        for (g, &o) in d.iter_mut().zip(out) {
            *g = if o > 0.0 { *g * scale } else { 0.0 };
        }
    }
}

/// Backward of a convolution for a group of images, given the gradients `dzs[i]` of their
/// pre-activations (`c_out × p` each): `dw += Σᵢ dzᵢ·im2col(xᵢ)ᵀ`, `db += Σ dz`, and, when `dxs`
/// is given, `dxs[i] += col2im(Wᵀ·dzᵢ)`; each as one GEMM over the group. `col` is scratch.
#[allow(clippy::too_many_arguments)]
pub fn conv_backward(
    g: &ConvGeom,
    xs: &[&[f32]],
    weight: &[f32],
    dzs: &[&[f32]],
    col: &mut Vec<f32>,
    dw: &mut [f32],
    db: &mut [f32],
    dxs: Option<&mut [Vec<f32>]>,
) {
    conv_backward_cols(g, &group_im2col(g, xs), weight, dzs, col, dw, db, dxs);
}

/// The im2col matrix of a group of images side by side (`kdim × n·p`), as
/// [`conv_relu_forward`] builds it.
pub fn group_im2col(g: &ConvGeom, xs: &[&[f32]]) -> Vec<f32> {
    let ld = xs.len() * g.p();
    let mut cols = vec![0f32; g.kdim() * ld];
    for (i, x) in xs.iter().enumerate() {
        im2col(g, x, &mut cols[i * g.p()..], ld);
    }
    cols
}

/// [`conv_backward`] from the group's im2col matrix `cols` (`kdim × n·p`, as the forward pass
/// built it: the training step keeps it rather than build it twice).
#[allow(clippy::too_many_arguments)]
pub fn conv_backward_cols(
    g: &ConvGeom,
    cols: &[f32],
    weight: &[f32],
    dzs: &[&[f32]],
    scratch: &mut Vec<f32>,
    dw: &mut [f32],
    db: &mut [f32],
    dxs: Option<&mut [Vec<f32>]>,
) {
    let (p, kd, n) = (g.p(), g.kdim(), dzs.len());
    let ld = n * p;
    assert_eq!(
        cols.len(),
        kd * ld,
        "conv_backward_cols: im2col of another shape"
    );
    let dcol_len = if dxs.is_some() { kd * ld } else { 0 };
    let (dz, dcol) = scratch_of(scratch, g.c_out * ld + dcol_len).split_at_mut(g.c_out * ld);
    for (i, dzi) in dzs.iter().enumerate() {
        for co in 0..g.c_out {
            dz[co * ld + i * p..][..p].copy_from_slice(&dzi[co * p..(co + 1) * p]);
        }
    }
    // dw (c_out × kdim) += dz (c_out × ld) · colsᵀ (ld × kdim)
    gemm(g.c_out, kd, ld, dw, true, dz, ld, 1, cols, 1, ld);
    for co in 0..g.c_out {
        db[co] += dz[co * ld..(co + 1) * ld].iter().sum::<f32>();
    }
    if let Some(dxs) = dxs {
        // dcol (kdim × ld) = Wᵀ (kdim × c_out) · dz (c_out × ld).
        gemm(kd, ld, g.c_out, dcol, false, weight, 1, kd, dz, ld, 1);
        for (i, dx) in dxs.iter_mut().enumerate() {
            col2im_add(g, &dcol[i * p..], ld, dx);
        }
    }
}

/// Geometry of a max-pool without padding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PoolGeom {
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub k: usize,
    pub stride: usize,
}

impl PoolGeom {
    pub fn h_out(&self) -> usize {
        (self.h - self.k) / self.stride + 1
    }
    pub fn w_out(&self) -> usize {
        (self.w - self.k) / self.stride + 1
    }
    pub fn out_len(&self) -> usize {
        self.c * self.h_out() * self.w_out()
    }
}

/// Max-pool forward of one image: the maximum of each window and the offset (within the
/// image) of its first maximal element.
pub fn max_pool_forward(g: &PoolGeom, x: &[f32], out: &mut [f32], argmax: &mut [u32]) {
    let (ho, wo) = (g.h_out(), g.w_out());
    for c in 0..g.c {
        let base = c * g.h * g.w;
        for oh in 0..ho {
            for ow in 0..wo {
                let mut best = f32::NEG_INFINITY;
                let mut at = base + oh * g.stride * g.w + ow * g.stride;
                for i in 0..g.k {
                    let r = base + (oh * g.stride + i) * g.w + ow * g.stride;
                    for j in 0..g.k {
                        let v = x[r + j];
                        if v > best {
                            best = v;
                            at = r + j;
                        }
                    }
                }
                let o = (c * ho + oh) * wo + ow;
                out[o] = best;
                argmax[o] = at as u32;
            }
        }
    }
}

/// Max-pool backward: `dx[argmax[o]] += dy[o]`.
pub fn max_pool_backward(argmax: &[u32], dy: &[f32], dx: &mut [f32]) {
    for (&a, &g) in argmax.iter().zip(dy) {
        dx[a as usize] += g;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn rand_vec(n: usize, rng: &mut rand_chacha::ChaCha8Rng) -> Vec<f32> {
        (0..n).map(|_| rng.gen_range(-1.0f32..1.0)).collect()
    }

    /// Direct f64 convolution (no bias).
    fn conv_ref(g: &ConvGeom, x: &[f32], w: &[f32]) -> Vec<f64> {
        let (ho, wo) = (g.h_out(), g.w_out());
        let mut out = vec![0f64; g.out_len()];
        for co in 0..g.c_out {
            for oh in 0..ho {
                for ow in 0..wo {
                    let mut s = 0f64;
                    for c in 0..g.c_in {
                        for i in 0..g.k {
                            for j in 0..g.k {
                                let ih = (oh * g.stride + i) as isize - g.pad as isize;
                                let iw = (ow * g.stride + j) as isize - g.pad as isize;
                                if ih < 0 || iw < 0 || ih >= g.h as isize || iw >= g.w as isize {
                                    continue;
                                }
                                s += x[(c * g.h + ih as usize) * g.w + iw as usize] as f64
                                    * w[((co * g.c_in + c) * g.k + i) * g.k + j] as f64;
                            }
                        }
                    }
                    out[(co * ho + oh) * wo + ow] = s;
                }
            }
        }
        out
    }

    fn close(a: f64, b: f64, scale: f64) -> bool {
        (a - b).abs() <= 1e-5 * scale.max(1e-3)
    }

    fn geoms() -> Vec<ConvGeom> {
        vec![
            // The network's own four (conv1 on a small input, the others at full size).
            ConvGeom {
                c_in: 3,
                c_out: 8,
                h: 20,
                w: 11,
                k: 7,
                stride: 2,
                pad: 3,
            },
            ConvGeom {
                c_in: 64,
                c_out: 64,
                h: 31,
                w: 13,
                k: 3,
                stride: 1,
                pad: 0,
            },
            ConvGeom {
                c_in: 5,
                c_out: 7,
                h: 9,
                w: 6,
                k: 3,
                stride: 2,
                pad: 1,
            },
            ConvGeom {
                c_in: 2,
                c_out: 3,
                h: 5,
                w: 5,
                k: 5,
                stride: 1,
                pad: 2,
            },
            ConvGeom {
                c_in: 1,
                c_out: 1,
                h: 4,
                w: 3,
                k: 3,
                stride: 3,
                pad: 2,
            },
        ]
    }

    #[test]
    fn conv_forward_equals_a_direct_f64_convolution() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for g in geoms() {
            let x = rand_vec(g.in_len(), &mut rng);
            let w = rand_vec(g.c_out * g.kdim(), &mut rng);
            let b = vec![0.0; g.c_out];
            let mut col = Vec::new();
            let mut out = vec![Vec::new(), Vec::new()];
            let x2: Vec<f32> = x.iter().map(|v| v * 0.5).collect();
            conv_relu_forward(
                &g,
                &[&x, &x2],
                &w,
                &b,
                &Dropout::none(),
                0,
                0,
                &mut col,
                &mut out,
            );
            let r2 = conv_ref(&g, &x2, &w);
            let scale2 = r2.iter().fold(0f64, |m, v| m.max(v.abs()));
            for (o, r) in out[1].iter().zip(&r2) {
                assert!(
                    close(*o as f64, r.max(0.0), scale2),
                    "{g:?}, 2nd image: {o} vs {r}"
                );
            }
            let out = &out[0];
            let r = conv_ref(&g, &x, &w);
            let scale = r.iter().fold(0f64, |m, v| m.max(v.abs()));
            for (o, r) in out.iter().zip(&r) {
                assert!(close(*o as f64, r.max(0.0), scale), "{g:?}: {o} vs {r}");
            }
        }
    }

    /// The scratch buffers are never read before they are written: a buffer left full of NaN
    /// (longer than needed) gives the same bits as a fresh one, forward and backward.
    #[test]
    fn stale_scratch_does_not_leak_into_results() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for g in geoms() {
            let x = rand_vec(g.in_len(), &mut rng);
            let x2: Vec<f32> = x.iter().map(|v| v * 0.5 - 0.1).collect();
            let w = rand_vec(g.c_out * g.kdim(), &mut rng);
            let b = rand_vec(g.c_out, &mut rng);
            let u = rand_vec(g.out_len(), &mut rng);
            let run = |col: &mut Vec<f32>| {
                let mut out = vec![Vec::new(), Vec::new()];
                let drop = Dropout::none();
                conv_relu_forward(&g, &[&x, &x2], &w, &b, &drop, 0, 0, col, &mut out);
                let cols = col[..g.kdim() * 2 * g.p()].to_vec();
                let (mut dw, mut db) = (vec![0.0; w.len()], vec![0.0; g.c_out]);
                let mut dxs = vec![vec![0.0; x.len()]; 2];
                conv_backward_cols(
                    &g,
                    &cols,
                    &w,
                    &[&u, &u],
                    col,
                    &mut dw,
                    &mut db,
                    Some(&mut dxs),
                );
                (out, dw, db, dxs)
            };
            let fresh = run(&mut Vec::new());
            let mut stale = vec![f32::NAN; 3 * (g.kdim() + g.c_out) * 2 * g.p()];
            let reused = run(&mut stale);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            for (a, b) in fresh.0.iter().zip(&reused.0) {
                assert_eq!(bits(a), bits(b), "{g:?}: forward");
            }
            assert_eq!(bits(&fresh.1), bits(&reused.1), "{g:?}: dw");
            assert_eq!(bits(&fresh.2), bits(&reused.2), "{g:?}: db");
            for (a, b) in fresh.3.iter().zip(&reused.3) {
                assert_eq!(bits(a), bits(b), "{g:?}: dx");
            }
            assert!(fresh.1.iter().all(|v| v.is_finite()));
        }
    }

    /// The gradients of L = Σ u ⊙ conv(x, W) are dW = Σ u·xᵀ-patches and dx = conv-adjoint of u;
    /// both against finite sums in f64.
    #[test]
    fn conv_gradients_equal_f64_references() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for g in geoms() {
            let x = rand_vec(g.in_len(), &mut rng);
            let w = rand_vec(g.c_out * g.kdim(), &mut rng);
            let u = rand_vec(g.out_len(), &mut rng);
            let mut col = Vec::new();
            let mut dw = vec![0.0; w.len()];
            let mut db = vec![0.0; g.c_out];
            let mut dxs = vec![vec![0.0; x.len()]];
            conv_backward(
                &g,
                &[&x],
                &w,
                &[&u],
                &mut col,
                &mut dw,
                &mut db,
                Some(&mut dxs),
            );
            let dx = &dxs[0];
            // L is linear in W and in x: dL/dW[e] = L(W = e-th unit) and likewise for x.
            let l = |x: &[f32], w: &[f32]| -> f64 {
                conv_ref(&g, x, w)
                    .iter()
                    .zip(&u)
                    .map(|(a, b)| a * *b as f64)
                    .sum()
            };
            let scale = 1.0 + g.p() as f64;
            for e in (0..w.len()).step_by((w.len() / 37).max(1)) {
                let mut we = vec![0.0; w.len()];
                we[e] = 1.0;
                assert!(close(dw[e] as f64, l(&x, &we), scale), "{g:?} dw[{e}]");
            }
            for e in (0..x.len()).step_by((x.len() / 37).max(1)) {
                let mut xe = vec![0.0; x.len()];
                xe[e] = 1.0;
                assert!(close(dx[e] as f64, l(&xe, &w), scale), "{g:?} dx[{e}]");
            }
            for co in 0..g.c_out {
                let s: f64 = u[co * g.p()..(co + 1) * g.p()]
                    .iter()
                    .map(|&v| v as f64)
                    .sum();
                assert!(close(db[co] as f64, s, scale));
            }
        }
    }

    #[test]
    fn fused_epilogue_and_its_backward() {
        let g = ConvGeom {
            c_in: 2,
            c_out: 4,
            h: 6,
            w: 5,
            k: 3,
            stride: 1,
            pad: 1,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let x = rand_vec(g.in_len(), &mut rng);
        let w = rand_vec(g.c_out * g.kdim(), &mut rng);
        let b = rand_vec(g.c_out, &mut rng);
        let d = Dropout::new(0.3, 99);
        let mut col = Vec::new();
        let mut outs = vec![Vec::new(), Vec::new()];
        // The second image of a group starting at batch index 5: mask indices from 6·out_len.
        conv_relu_forward(&g, &[&x, &x], &w, &b, &d, 2, 5, &mut col, &mut outs);
        let out = outs.pop().unwrap();
        let first = (6 * g.out_len()) as u64;
        let r = conv_ref(&g, &x, &w);
        let mut grad = vec![1.0f32; out.len()];
        relu_dropout_backward(&out, &mut grad, d.scale);
        for (q, (&o, &z)) in out.iter().zip(&r).enumerate() {
            let z = z + b[q / g.p()] as f64;
            let m = d.factor(2, first + q as u64) as f64;
            assert!(close(o as f64, m * z.max(0.0), 10.0));
            let want = if z > 0.0 { m } else { 0.0 };
            assert!((grad[q] as f64 - want).abs() < 1e-6);
        }
    }

    #[test]
    fn dropout_masks_keep_the_configured_share_and_are_reproducible() {
        let d = Dropout::new(0.1, 12345);
        let n = 200_000u64;
        let kept = (0..n).filter(|&i| d.keeps(1, i)).count() as f64 / n as f64;
        assert!((kept - 0.9).abs() < 0.005, "{kept}");
        let again: Vec<bool> = (0..1000)
            .map(|i| Dropout::new(0.1, 12345).keeps(1, i))
            .collect();
        let first: Vec<bool> = (0..1000).map(|i| d.keeps(1, i)).collect();
        assert_eq!(first, again);
        let other: Vec<bool> = (0..1000).map(|i| d.keeps(2, i)).collect();
        assert_ne!(first, other, "layers draw different masks");
        assert!((0..1000).all(|i| Dropout::new(0.0, 5).keeps(0, i)));
        assert_eq!(Dropout::new(0.1, 5).scale, (1.0 / 0.9) as f32);
    }

    /// `apply_mask`, the fused epilogue and its backward give what the per-element `factor`
    /// gives, bit for bit, on every SIMD path this CPU has, at an odd offset and length.
    #[test]
    fn masking_a_run_equals_the_per_element_factor() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let v: Vec<f32> = (0..1037).map(|_| rng.gen_range(0.0f32..3.0)).collect();
        let d = Dropout::new(0.3, 987);
        let want: Vec<f32> = v
            .iter()
            .enumerate()
            .map(|(q, x)| x * d.factor(3, 1_000_003 + q as u64))
            .collect();
        let b = -0.7f32;
        let src: Vec<f32> = v.iter().map(|x| x - 1.5).collect();
        let want_fused: Vec<f32> = src
            .iter()
            .enumerate()
            .map(|(q, x)| (x + b).max(0.0) * d.factor(3, 1_000_003 + q as u64))
            .collect();
        let grad: Vec<f32> = src.iter().map(|x| x * 3.0).collect();
        let want_back: Vec<f32> = grad
            .iter()
            .zip(&want_fused)
            .map(|(g, o)| if *o > 0.0 { g * d.scale } else { 0.0 })
            .collect();
        for cap in [4, 3, 0] {
            SIMD_CAP.with(|c| c.set(cap));
            let mut masked = v.clone();
            apply_mask(&d, 3, 1_000_003, &mut masked);
            assert_eq!(masked, want, "apply_mask, path {cap}");
            let mut fused = vec![0.0; src.len()];
            bias_relu_mask(&src, b, &mut fused, &d, 3, 1_000_003);
            assert_eq!(fused, want_fused, "bias_relu_mask, path {cap}");
            let mut back = grad.clone();
            relu_dropout_backward(&fused, &mut back, d.scale);
            assert_eq!(back, want_back, "relu_dropout_backward, path {cap}");
        }
        SIMD_CAP.with(|c| c.set(4));
        assert!(
            want.iter().filter(|x| **x == 0.0).count() > 200,
            "some are dropped"
        );
        let mut none = v.clone();
        apply_mask(&Dropout::none(), 3, 0, &mut none);
        assert_eq!(none, v);
    }

    #[test]
    fn max_pool_picks_the_first_maximum_and_routes_the_gradient_there() {
        let g = PoolGeom {
            c: 2,
            h: 7,
            w: 5,
            k: 3,
            stride: 2,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut x = rand_vec(g.c * g.h * g.w, &mut rng);
        x[0] = 5.0;
        x[1] = 5.0; // a tie: the first wins
        let mut out = vec![0.0; g.out_len()];
        let mut am = vec![0u32; g.out_len()];
        max_pool_forward(&g, &x, &mut out, &mut am);
        assert_eq!((out[0], am[0]), (5.0, 0));
        for c in 0..g.c {
            for oh in 0..g.h_out() {
                for ow in 0..g.w_out() {
                    let mut m = f32::NEG_INFINITY;
                    for i in 0..3 {
                        for j in 0..3 {
                            m = m.max(x[(c * g.h + oh * 2 + i) * g.w + ow * 2 + j]);
                        }
                    }
                    assert_eq!(out[(c * g.h_out() + oh) * g.w_out() + ow], m);
                }
            }
        }
        let dy = rand_vec(g.out_len(), &mut rng);
        let mut dx = vec![0.0; x.len()];
        max_pool_backward(&am, &dy, &mut dx);
        let total: f32 = dx.iter().sum();
        assert!((total - dy.iter().sum::<f32>()).abs() < 1e-5);
        assert_eq!(dx[0], dy[0]);
    }
}
