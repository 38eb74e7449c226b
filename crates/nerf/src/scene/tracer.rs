//! The independent reference renderer: an analytic ray tracer in plain f64.
//!
//! Spheres, axis-aligned boxes, infinite planes and an enclosing sky dome
//! with procedural textures (checker, stripes, gradient, all functions of
//! the world position), Lambertian shading from one fixed directional light
//! plus ambient, and hard shadows. A dome is the environment: seen from
//! inside, shown as its texture unlit, and it casts no shadow (the light is
//! outside it). Everything is deterministic: no randomness lives here.

/// A 3-vector in world space.
pub type V3 = [f64; 3];

pub(crate) fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub(crate) fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub(crate) fn normalize(a: V3) -> V3 {
    scale(a, 1.0 / dot(a, a).sqrt())
}
fn lerp(a: V3, b: V3, t: f64) -> V3 {
    add(scale(a, 1.0 - t), scale(b, t))
}

/// A ray `origin + t * dir`, `t > 0`. `dir` need not be unit length, but
/// distances are in units of `|dir|`.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: V3,
    pub dir: V3,
}

impl Ray {
    pub fn at(&self, t: f64) -> V3 {
        add(self.origin, scale(self.dir, t))
    }
}

/// Analytic geometry.
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    Sphere {
        center: V3,
        radius: f64,
    },
    /// Axis-aligned box between `min` and `max`.
    Box {
        min: V3,
        max: V3,
    },
    /// The infinite plane through `point` with unit `normal`; either side
    /// is hit, and the normal returned faces the ray.
    Plane {
        point: V3,
        normal: V3,
    },
    /// The inside of a sphere: the environment around the cameras. Only
    /// rays from inside hit it (at the far root), with the normal pointing
    /// inwards.
    Dome {
        center: V3,
        radius: f64,
    },
}

/// The sky dome's radius in [`Scene::unbounded`]: the environment at
/// about 2.5 camera distances (the cameras are 4 from the origin).
pub const UNBOUNDED_DOME_RADIUS: f64 = 10.0;

/// Nearest hits closer than this are ignored (self-intersection guard).
pub const T_EPS: f64 = 1e-9;

impl Shape {
    /// Nearest intersection `t > T_EPS` and the outward unit normal there.
    pub fn intersect(&self, ray: &Ray) -> Option<(f64, V3)> {
        match *self {
            Shape::Sphere { center, radius } => {
                let oc = sub(ray.origin, center);
                let a = dot(ray.dir, ray.dir);
                let half_b = dot(oc, ray.dir);
                let c = dot(oc, oc) - radius * radius;
                let disc = half_b * half_b - a * c;
                if disc < 0.0 || a == 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                let mut t = (-half_b - sq) / a;
                if t <= T_EPS {
                    t = (-half_b + sq) / a;
                    if t <= T_EPS {
                        return None;
                    }
                }
                let n = scale(sub(ray.at(t), center), 1.0 / radius);
                Some((t, n))
            }
            Shape::Box { min, max } => {
                let mut t0 = f64::NEG_INFINITY;
                let mut t1 = f64::INFINITY;
                let (mut axis0, mut axis1) = (0usize, 0usize);
                for i in 0..3 {
                    if ray.dir[i] == 0.0 {
                        if ray.origin[i] < min[i] || ray.origin[i] > max[i] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / ray.dir[i];
                    let (mut a, mut b) = (
                        (min[i] - ray.origin[i]) * inv,
                        (max[i] - ray.origin[i]) * inv,
                    );
                    if a > b {
                        std::mem::swap(&mut a, &mut b);
                    }
                    if a > t0 {
                        t0 = a;
                        axis0 = i;
                    }
                    if b < t1 {
                        t1 = b;
                        axis1 = i;
                    }
                }
                if t0 > t1 {
                    return None;
                }
                let (t, axis) = if t0 > T_EPS {
                    (t0, axis0)
                } else if t1 > T_EPS {
                    (t1, axis1)
                } else {
                    return None;
                };
                let p = ray.at(t);
                let mid = 0.5 * (min[axis] + max[axis]);
                let mut n = [0.0; 3];
                n[axis] = if p[axis] > mid { 1.0 } else { -1.0 };
                Some((t, n))
            }
            Shape::Plane { point, normal } => {
                let den = dot(ray.dir, normal);
                if den == 0.0 {
                    return None;
                }
                let t = dot(sub(point, ray.origin), normal) / den;
                if t <= T_EPS {
                    return None;
                }
                Some((t, if den < 0.0 { normal } else { scale(normal, -1.0) }))
            }
            Shape::Dome { center, radius } => {
                let oc = sub(ray.origin, center);
                let a = dot(ray.dir, ray.dir);
                let half_b = dot(oc, ray.dir);
                let c = dot(oc, oc) - radius * radius;
                let disc = half_b * half_b - a * c;
                // Outside the dome (c > 0) nothing is hit: it is seen from inside only.
                if c > 0.0 || disc < 0.0 || a == 0.0 {
                    return None;
                }
                let t = (-half_b + disc.sqrt()) / a;
                if t <= T_EPS {
                    return None;
                }
                Some((t, scale(sub(center, ray.at(t)), 1.0 / radius)))
            }
        }
    }

    /// Distance from `p` to the shape's surface (inside or out): exact for
    /// spheres and boxes (the box's signed distance, Quilez's formula).
    pub fn surface_distance(&self, p: V3) -> f64 {
        match *self {
            Shape::Sphere { center, radius } => (dot(sub(p, center), sub(p, center)).sqrt() - radius).abs(),
            Shape::Box { min, max } => {
                let q = [0, 1, 2].map(|a| (min[a] - p[a]).max(p[a] - max[a]));
                let outside = q.iter().map(|v| v.max(0.0).powi(2)).sum::<f64>().sqrt();
                let inside = q.iter().cloned().fold(f64::NEG_INFINITY, f64::max).min(0.0);
                (outside + inside).abs()
            }
            Shape::Plane { point, normal } => dot(sub(p, point), normal).abs(),
            Shape::Dome { center, radius } => (dot(sub(p, center), sub(p, center)).sqrt() - radius).abs(),
        }
    }
}

/// Procedural albedo from the world position.
#[derive(Clone, Copy, Debug)]
pub enum Texture {
    Solid(V3),
    /// 3-D checkerboard of cells `size` wide.
    Checker {
        size: f64,
        a: V3,
        b: V3,
    },
    /// Bands along `axis` (0, 1, 2) of period `period`.
    Stripes {
        axis: usize,
        period: f64,
        a: V3,
        b: V3,
    },
    /// Linear blend from `a` at `from` to `b` at `to` along `axis`.
    Gradient {
        axis: usize,
        from: f64,
        to: f64,
        a: V3,
        b: V3,
    },
}

impl Texture {
    pub fn albedo(&self, p: V3) -> V3 {
        match *self {
            Texture::Solid(c) => c,
            Texture::Checker { size, a, b } => {
                let s: i64 = p.iter().map(|x| (x / size).floor() as i64).sum();
                if s.rem_euclid(2) == 0 {
                    a
                } else {
                    b
                }
            }
            Texture::Stripes { axis, period, a, b } => {
                if (p[axis] / period).rem_euclid(1.0) < 0.5 {
                    a
                } else {
                    b
                }
            }
            Texture::Gradient {
                axis,
                from,
                to,
                a,
                b,
            } => lerp(a, b, ((p[axis] - from) / (to - from)).clamp(0.0, 1.0)),
        }
    }
}

/// One textured object.
#[derive(Clone, Copy, Debug)]
pub struct Object {
    pub shape: Shape,
    pub texture: Texture,
}

/// A surface hit.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f64,
    pub normal: V3,
    pub object: usize,
}

/// A scene: objects, a directional light (unit vector towards the light),
/// and ambient and diffuse strengths.
#[derive(Clone, Debug)]
pub struct Scene {
    pub objects: Vec<Object>,
    pub light_dir: V3,
    pub ambient: f64,
    pub diffuse: f64,
    pub shadows: bool,
}

impl Scene {
    /// The built-in demo composition, inside [-1.5, 1.5]^3 (world Z up, as
    /// in the Blender scenes): a checkered box as a pedestal, a striped
    /// sphere on it, a gradient sphere and a checkered sphere beside it, a
    /// small solid sphere floating above. No ground plane, so the background
    /// is transparent.
    pub fn builtin() -> Scene {
        let red = [0.85, 0.2, 0.15];
        let white = [0.95, 0.95, 0.9];
        let blue = [0.15, 0.3, 0.85];
        let yellow = [0.95, 0.8, 0.2];
        let green = [0.2, 0.7, 0.3];
        let dark = [0.1, 0.1, 0.12];
        Scene {
            objects: vec![
                Object {
                    shape: Shape::Box {
                        min: [-0.8, -0.8, -1.0],
                        max: [0.8, 0.8, -0.4],
                    },
                    // Cell size 0.32 keeps cell boundaries off the faces (no speckle).
                    texture: Texture::Checker {
                        size: 0.32,
                        a: white,
                        b: dark,
                    },
                },
                Object {
                    shape: Shape::Sphere {
                        center: [0.0, 0.0, 0.15],
                        radius: 0.55,
                    },
                    texture: Texture::Stripes {
                        axis: 2,
                        period: 0.25,
                        a: red,
                        b: white,
                    },
                },
                Object {
                    shape: Shape::Sphere {
                        center: [0.95, -0.55, -0.6],
                        radius: 0.4,
                    },
                    texture: Texture::Gradient {
                        axis: 2,
                        from: -1.0,
                        to: -0.2,
                        a: blue,
                        b: yellow,
                    },
                },
                Object {
                    shape: Shape::Sphere {
                        center: [-0.85, 0.75, -0.65],
                        radius: 0.35,
                    },
                    texture: Texture::Checker {
                        size: 0.15,
                        a: green,
                        b: white,
                    },
                },
                Object {
                    shape: Shape::Sphere {
                        center: [0.45, 0.6, 0.95],
                        radius: 0.2,
                    },
                    texture: Texture::Solid(yellow),
                },
            ],
            light_dir: normalize([0.4, -0.5, 0.75]),
            ambient: 0.25,
            diffuse: 0.8,
            shadows: true,
        }
    }

    /// The unbounded capture's scene ([`crate::scene::capture`]): the
    /// built-in objects standing on a checkered ground plane at z = -1
    /// (the pedestal's and the two low spheres' bottoms), under a
    /// checkered sky dome of radius [`UNBOUNDED_DOME_RADIUS`] around the
    /// origin, so every ray from a camera inside it hits something: no
    /// pixel is transparent.
    pub fn unbounded() -> Scene {
        let mut scene = Scene::builtin();
        scene.objects.push(Object {
            shape: Shape::Plane {
                point: [0.0, 0.0, -1.0],
                normal: [0.0, 0.0, 1.0],
            },
            // -1 / 1.7 is not an integer: no cell boundary on the plane
            // itself, where rounding would speckle the 3-D checker. Cells
            // a few pixels wide or more in small views (a finer checker is
            // noise a small model cannot learn in a short run).
            texture: Texture::Checker {
                size: 1.7,
                a: [0.55, 0.5, 0.4],
                b: [0.3, 0.45, 0.25],
            },
        });
        scene.objects.push(Object {
            shape: Shape::Dome {
                center: [0.0; 3],
                radius: UNBOUNDED_DOME_RADIUS,
            },
            texture: Texture::Checker {
                size: 4.3,
                a: [0.55, 0.7, 0.95],
                b: [0.85, 0.9, 0.95],
            },
        });
        scene
    }

    /// The nearest hit over all objects.
    pub fn hit(&self, ray: &Ray) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for (i, o) in self.objects.iter().enumerate() {
            if let Some((t, normal)) = o.shape.intersect(ray) {
                if best.is_none_or(|b| t < b.t) {
                    best = Some(Hit {
                        t,
                        normal,
                        object: i,
                    });
                }
            }
        }
        best
    }

    /// Whether a shadow ray hits anything but the dome (the light is
    /// outside the environment).
    fn occluded(&self, ray: &Ray) -> bool {
        self.objects.iter().any(|o| !matches!(o.shape, Shape::Dome { .. }) && o.shape.intersect(ray).is_some())
    }

    /// Distance from `p` to the nearest object surface. Where objects
    /// overlap, a surface buried in another object still counts (the
    /// distance is then a lower bound).
    pub fn surface_distance(&self, p: V3) -> f64 {
        self.objects.iter().map(|o| o.shape.surface_distance(p)).fold(f64::INFINITY, f64::min)
    }

    /// Whether `p` can be seen from `eye`: no surface on the segment between
    /// them closer to `eye` than `|p - eye| - slack`.
    pub fn visible_from(&self, eye: V3, p: V3, slack: f64) -> bool {
        let dir = sub(p, eye);
        let len = dot(dir, dir).sqrt();
        match self.hit(&Ray { origin: eye, dir }) {
            Some(h) => h.t * len >= len - slack,
            None => true,
        }
    }

    /// Shaded linear RGB in [0, 1] of the first surface along `ray`, or
    /// `None` when it escapes (transparent background).
    pub fn shade(&self, ray: &Ray) -> Option<V3> {
        let h = self.hit(ray)?;
        let p = ray.at(h.t);
        let albedo = self.objects[h.object].texture.albedo(p);
        if let Shape::Dome { .. } = self.objects[h.object].shape {
            // The sky: its own colour, unlit.
            return Some(albedo.map(|c| c.clamp(0.0, 1.0)));
        }
        let mut lambert = dot(h.normal, self.light_dir).max(0.0);
        if lambert > 0.0 && self.shadows {
            let shadow = Ray {
                origin: add(p, scale(h.normal, 1e-6)),
                dir: self.light_dir,
            };
            if self.occluded(&shadow) {
                lambert = 0.0;
            }
        }
        let k = self.ambient + self.diffuse * lambert;
        Some(albedo.map(|c| (c * k).clamp(0.0, 1.0)))
    }
}
