// common/trunc_exp: the backward of instant-ngp's "trunc_exp" activation,
// shared by the two families that apply it (mlp: the Exponential output
// activation; network: sigma = trunc_exp(d_0) in the glue).
//
// The forward is the plain exp (overflowing to +inf above z = 88.7). The
// backward clamps the exponent at +-15 (nerfacc's trunc_exp; redpill clamps
// the logit at +-15 too), so an exploding logit early in training cannot
// produce an infinite gradient: it is the true derivative for |z| <= 15 only.

// |z| beyond which trunc_exp's gradient is clamped.
const TRUNC_EXP_CLAMP: f32 = 15.0;

// d trunc_exp / dz as the backwards use it: exp(clamp(z, -15, 15)).
fn trunc_exp_grad(z: f32) -> f32 {
    return exp(clamp(z, -TRUNC_EXP_CLAMP, TRUNC_EXP_CLAMP));
}
