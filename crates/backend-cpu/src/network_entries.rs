//! The cpu device's `kernels/network.wgsl` entries (the instant-NGP
//! network's glue), computed by [`yamata_reference::network`].

use yamata_compute::{Error, Result, Specialization};

use crate::entries::Entry;
use crate::memory::Bindings;
use yamata_reference::network;

use yamata_kernels::network::GlueParams;

#[derive(Clone, Copy, Debug)]
pub(crate) struct GluePlan {
    forward: bool,
    n: usize,
    density_width: usize,
    sh_width: usize,
}

fn width(spec: &Specialization, name: &str) -> usize {
    spec.get(name).map_or(16, |&v| v as usize)
}

pub(crate) fn plan(
    entry: Entry,
    p: &GlueParams,
    spec: &Specialization,
    fits: &dyn Fn(usize, u64, &str) -> Result<()>,
) -> Result<GluePlan> {
    let (dw, sw) = (width(spec, "DENSITY_WIDTH"), width(spec, "SH_WIDTH"));
    let n = u64::from(p.n);
    let (d, s, c) = (n * dw as u64, n * sw as u64, n * (dw + sw) as u64);
    let forward = entry == Entry::GlueForward;
    if forward {
        fits(0, d, "density output rows")?;
        fits(1, s, "SH rows")?;
        fits(2, n, "one sigma per row")?;
        fits(3, c, "color input rows")?;
    } else {
        fits(0, d, "density output rows")?;
        fits(1, n, "one dL/dsigma per row")?;
        fits(2, c, "dL/dcolor_in rows")?;
        fits(3, d, "dL/ddensity_out rows")?;
    }
    Ok(GluePlan { forward, n: p.n as usize, density_width: dw, sh_width: sw })
}

impl GluePlan {
    pub(crate) fn run(self, kernel: &str, mut b: Bindings<'_>) -> Result<()> {
        let short = |what: &str| Error::InvalidLaunch { kernel: kernel.into(), reason: format!("{what} is too short") };
        let (n, dw, sw) = (self.n, self.density_width, self.sh_width);
        let d_out = b.read::<f32>(0)?.get(..n * dw).ok_or_else(|| short("the density output"))?;
        if self.forward {
            let sh = b.read::<f32>(1)?.get(..n * sw).ok_or_else(|| short("the SH encoding"))?;
            let (sigma, color_in) = network::forward(d_out, sh, dw, sw);
            for (o, v) in b.write::<f32>(2)?.iter_mut().zip(sigma) {
                *o = v as f32;
            }
            for (o, v) in b.write::<f32>(3)?.iter_mut().zip(color_in) {
                *o = v as f32;
            }
        } else {
            let d_sigma = b.read::<f32>(1)?.get(..n).ok_or_else(|| short("dL/dsigma"))?;
            let d_color = b.read::<f32>(2)?.get(..n * (dw + sw)).ok_or_else(|| short("dL/dcolor_in"))?;
            let d = network::backward(d_out, d_sigma, d_color, dw, sw);
            for (o, v) in b.write::<f32>(3)?.iter_mut().zip(d) {
                *o = v as f32;
            }
        }
        Ok(())
    }
}
