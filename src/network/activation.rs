//! Element-wise activation functions of dense layers, convolutions and activation layers.

use crate::error::{Error, Result};

/// An element-wise activation (FORMAT.md, section 2.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Activation {
    /// The identity.
    Linear,
    /// `max(x, 0)`.
    Relu,
    /// `x` for `x >= 0`, else `alpha x`.
    LeakyRelu {
        /// Slope for negative inputs (default 0.01).
        alpha: f32,
    },
    /// `x` for `x > 0`, else `alpha (exp(x) - 1)`.
    Elu {
        /// Scale of the negative part (default 1.0).
        alpha: f32,
    },
    /// Hyperbolic tangent.
    Tanh,
    /// Logistic sigmoid `1 / (1 + exp(-x))`.
    Sigmoid,
}

impl Activation {
    /// The activation's name in a dynamics file.
    pub fn name(&self) -> &'static str {
        match self {
            Activation::Linear => "linear",
            Activation::Relu => "relu",
            Activation::LeakyRelu { .. } => "leaky_relu",
            Activation::Elu { .. } => "elu",
            Activation::Tanh => "tanh",
            Activation::Sigmoid => "sigmoid",
        }
    }

    /// The activation named `name`, with `alpha` for `leaky_relu` (default 0.01) and `elu`
    /// (default 1.0); an unknown name or a non-finite alpha is an error naming it.
    pub fn from_name(name: &str, alpha: Option<f64>) -> Result<Activation> {
        let alpha_or = |default: f32| -> Result<f32> {
            match alpha {
                None => Ok(default),
                Some(a) if a.is_finite() => Ok(a as f32),
                Some(a) => Err(Error::InvalidArgument(format!(
                    "activation `{name}`: alpha {a} is not finite"
                ))),
            }
        };
        Ok(match name {
            "linear" => Activation::Linear,
            "relu" => Activation::Relu,
            "leaky_relu" => Activation::LeakyRelu { alpha: alpha_or(0.01)? },
            "elu" => Activation::Elu { alpha: alpha_or(1.0)? },
            "tanh" => Activation::Tanh,
            "sigmoid" => Activation::Sigmoid,
            _ => {
                return Err(Error::Unsupported(format!(
                "unknown activation `{name}` (known: linear, relu, leaky_relu, elu, tanh, sigmoid)"
            )))
            }
        })
    }

    /// The activation of one value.
    #[inline]
    pub fn eval(&self, x: f32) -> f32 {
        match *self {
            Activation::Linear => x,
            Activation::Relu => x.max(0.0),
            Activation::LeakyRelu { alpha } => {
                if x >= 0.0 {
                    x
                } else {
                    alpha * x
                }
            }
            Activation::Elu { alpha } => {
                if x > 0.0 {
                    x
                } else {
                    alpha * x.exp_m1()
                }
            }
            Activation::Tanh => x.tanh(),
            Activation::Sigmoid => crate::kernels::scalar::sigmoid(x),
        }
    }

    /// Applies the activation to every value in place.
    pub fn apply(&self, x: &mut [f32]) {
        if *self == Activation::Linear {
            return;
        }
        for v in x {
            *v = self.eval(*v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn activations_by_name() {
        let cases: [(&str, Option<f64>, f32, f32); 8] = [
            ("linear", None, -2.0, -2.0),
            ("relu", None, -2.0, 0.0),
            ("relu", None, 3.0, 3.0),
            ("leaky_relu", None, -2.0, -0.02),
            ("leaky_relu", Some(0.2), -2.0, -0.4),
            ("elu", None, -1.0, (-1.0f64).exp_m1() as f32),
            ("tanh", None, 0.5, 0.5f64.tanh() as f32),
            ("sigmoid", None, 2.0, (1.0 / (1.0 + (-2.0f64).exp())) as f32),
        ];
        for (name, alpha, x, y) in cases {
            let a = Activation::from_name(name, alpha).unwrap();
            assert_eq!(a.name(), name);
            assert!((a.eval(x) - y).abs() < 1e-7, "{name}({x}) = {} not {y}", a.eval(x));
        }
        let e = Activation::from_name("swish", None).unwrap_err().to_string();
        assert!(e.contains("swish"), "{e}");
        assert!(Activation::from_name("elu", Some(f64::NAN)).is_err());
    }
}
