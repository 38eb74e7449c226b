//! `kernels/network.wgsl`: the glue of the instant-NGP network between the
//! density MLP, the direction encoding and the color MLP (sigma =
//! trunc_exp(d_0); the color input is `[SH(direction) | d]`).

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;

wgsl_struct! {
    #[derive(Eq)]
    pub struct GlueParams {
        /// Samples.
        pub n: u32,
    }
}

kernel_family! {
    family: NETWORK;

    /// `fw_sigma` and `fw_color_in` from the density MLP's output and the
    /// direction encoding.
    Forward = "forward"; params GlueParams; {
        fw_density_out: read f32,
        fw_sh: read f32,
        fw_sigma: read_write f32,
        fw_color_in: read_write f32,
    }

    /// dL/d(density output) from dL/dsigma and dL/d(color input).
    Backward = "backward"; params GlueParams; {
        bw_density_out: read f32,
        bw_d_sigma: read f32,
        bw_d_color_in: read f32,
        bw_d_density_out: read_write f32,
    }
}
