//! Packing: blocks of `A` and `B` copied into the order the micro-kernel reads them, padded
//! with zeros to whole tiles.

use crate::MatRef;

/// A reusable packing buffer whose data starts on a 64-byte boundary.
#[derive(Default)]
pub(crate) struct Buffer {
    raw: Vec<f32>,
}

impl Buffer {
    /// `len` floats, 64-byte aligned (their old contents are overwritten by the packers).
    fn take(&mut self, len: usize) -> &mut [f32] {
        const ALIGN: usize = 16; // floats
        if self.raw.len() < len + ALIGN {
            self.raw = vec![0.0; len + ALIGN];
        }
        let offset = self.raw.as_ptr().align_offset(64).min(ALIGN);
        &mut self.raw[offset..offset + len]
    }

    /// `A[ic..ic + mc, pc..pc + kc]` as panels of `mr` rows: panel `i`, depth `p`, row `r` at
    /// `(i * kc + p) * mr + r`, zero-padded to whole panels.
    pub fn pack_a(
        &mut self,
        a: MatRef<'_>,
        ic: usize,
        mc: usize,
        pc: usize,
        kc: usize,
        mr: usize,
    ) -> &[f32] {
        let panels = mc.div_ceil(mr);
        let buf = self.take(panels * kc * mr);
        let (rs, cs) = (a.row_stride, a.col_stride);
        for i in 0..panels {
            let panel = &mut buf[i * kc * mr..(i + 1) * kc * mr];
            let r0 = i * mr;
            let rows = mr.min(mc - r0);
            if rows < mr {
                panel.fill(0.0);
            }
            if cs == 1 {
                // Rows contiguous: read each row along k.
                for r in 0..rows {
                    let start = (ic + r0 + r) * rs + pc;
                    let src = &a.data[start..start + kc];
                    for (p, &v) in src.iter().enumerate() {
                        panel[p * mr + r] = v;
                    }
                }
            } else if rs == 1 {
                // Columns contiguous: copy the panel's rows at each depth.
                for p in 0..kc {
                    let base = ic + r0 + (pc + p) * cs;
                    panel[p * mr..p * mr + rows].copy_from_slice(&a.data[base..base + rows]);
                }
            } else {
                // Neither stride 1: element by element.
                for p in 0..kc {
                    let base = (ic + r0) * rs + (pc + p) * cs;
                    let dst = &mut panel[p * mr..p * mr + rows];
                    for (r, d) in dst.iter_mut().enumerate() {
                        *d = a.data[base + r * rs];
                    }
                }
            }
        }
        buf
    }

    /// `B[pc..pc + kc, jc..jc + nc]` as panels of `nr` columns: panel `j`, depth `p`,
    /// column `q` at `(j * kc + p) * nr + q`, which is [`pack_a`](Self::pack_a) of `B^T`.
    pub fn pack_b(
        &mut self,
        b: MatRef<'_>,
        pc: usize,
        kc: usize,
        jc: usize,
        nc: usize,
        nr: usize,
    ) -> &[f32] {
        self.pack_a(b.t(), jc, nc, pc, kc, nr)
    }
}
