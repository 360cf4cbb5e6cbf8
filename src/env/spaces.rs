//! Gymnasium-style spaces: `Box`, `Discrete`, `MultiDiscrete` and `Dict`, with `contains` and seeded `sample`.
use ndarray::ArrayD;
use rand::Rng;
use serde::Serialize;

/// Element type of a `Box` space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum DType {
    U8,
    F32,
}

/// A space of observations or actions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Space {
    /// An array of `shape` with every element in `[low, high]` (`high` may be infinite).
    Box {
        shape: Vec<usize>,
        low: f64,
        high: f64,
        dtype: DType,
    },
    /// An integer in `0..n`.
    Discrete { n: usize },
    /// Integers `x[i]` in `0..nvec[i]`.
    MultiDiscrete { nvec: Vec<usize> },
    /// Named sub-spaces.
    Dict(Vec<(String, Space)>),
}

/// A value of some space.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    U8(ArrayD<u8>),
    F32(ArrayD<f32>),
    Int(i64),
    Ints(Vec<i64>),
    Dict(Vec<(String, Value)>),
}

impl Space {
    /// Whether `v` is an element of this space (type, shape and bounds).
    pub fn contains(&self, v: &Value) -> bool {
        match (self, v) {
            (
                Space::Box {
                    shape,
                    low,
                    high,
                    dtype: DType::U8,
                },
                Value::U8(a),
            ) => {
                a.shape() == shape.as_slice()
                    && a.iter().all(|&x| (x as f64) >= *low && (x as f64) <= *high)
            }
            (
                Space::Box {
                    shape,
                    low,
                    high,
                    dtype: DType::F32,
                },
                Value::F32(a),
            ) => {
                a.shape() == shape.as_slice()
                    && a.iter()
                        .all(|&x| !x.is_nan() && (x as f64) >= *low && (x as f64) <= *high)
            }
            (Space::Discrete { n }, Value::Int(x)) => *x >= 0 && (*x as usize) < *n,
            (Space::MultiDiscrete { nvec }, Value::Ints(xs)) => {
                xs.len() == nvec.len()
                    && xs
                        .iter()
                        .zip(nvec)
                        .all(|(&x, &n)| x >= 0 && (x as usize) < n)
            }
            (Space::Dict(spaces), Value::Dict(values)) => {
                spaces.len() == values.len()
                    && spaces
                        .iter()
                        .zip(values)
                        .all(|((ks, s), (kv, v))| ks == kv && s.contains(v))
            }
            _ => false,
        }
    }

    /// A uniformly drawn element (for `Box` with an infinite bound, drawn in `[low, low + 10]`).
    pub fn sample(&self, rng: &mut impl Rng) -> Value {
        match self {
            Space::Box {
                shape,
                low,
                high,
                dtype,
            } => {
                let hi = if high.is_finite() { *high } else { low + 10.0 };
                let n: usize = shape.iter().product();
                match dtype {
                    DType::U8 => Value::U8(
                        ArrayD::from_shape_vec(
                            shape.clone(),
                            (0..n)
                                .map(|_| rng.random_range(*low as u8..=hi as u8))
                                .collect(),
                        )
                        .expect("shape matches length"),
                    ),
                    DType::F32 => Value::F32(
                        ArrayD::from_shape_vec(
                            shape.clone(),
                            (0..n)
                                .map(|_| rng.random_range(*low as f32..=hi as f32))
                                .collect(),
                        )
                        .expect("shape matches length"),
                    ),
                }
            }
            Space::Discrete { n } => Value::Int(rng.random_range(0..*n as i64)),
            Space::MultiDiscrete { nvec } => Value::Ints(
                nvec.iter()
                    .map(|&n| rng.random_range(0..n as i64))
                    .collect(),
            ),
            Space::Dict(spaces) => Value::Dict(
                spaces
                    .iter()
                    .map(|(k, s)| (k.clone(), s.sample(rng)))
                    .collect(),
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn samples_are_contained_and_seeded() {
        let space = Space::Dict(vec![
            (
                "img".into(),
                Space::Box {
                    shape: vec![4, 5, 3],
                    low: 0.0,
                    high: 255.0,
                    dtype: DType::U8,
                },
            ),
            (
                "depth".into(),
                Space::Box {
                    shape: vec![4, 5],
                    low: 0.0,
                    high: f64::INFINITY,
                    dtype: DType::F32,
                },
            ),
            ("u".into(), Space::Discrete { n: 3 }),
            (
                "a".into(),
                Space::MultiDiscrete {
                    nvec: vec![256, 256, 256, 256],
                },
            ),
        ]);
        let mut r1 = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut r2 = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20 {
            let v = space.sample(&mut r1);
            assert!(space.contains(&v));
            assert_eq!(v, space.sample(&mut r2));
        }
    }

    #[test]
    fn out_of_space_values_are_rejected() {
        let a = Space::MultiDiscrete { nvec: vec![4, 4] };
        assert!(!a.contains(&Value::Ints(vec![4, 0])));
        assert!(!a.contains(&Value::Ints(vec![-1, 0])));
        assert!(!a.contains(&Value::Ints(vec![1])));
        assert!(!Space::Discrete { n: 2 }.contains(&Value::Int(2)));
        let b = Space::Box {
            shape: vec![2],
            low: 0.0,
            high: f64::INFINITY,
            dtype: DType::F32,
        };
        assert!(!b.contains(&Value::F32(
            ArrayD::from_shape_vec(vec![2], vec![1.0, f32::NAN]).unwrap()
        )));
        assert!(b.contains(&Value::F32(
            ArrayD::from_shape_vec(vec![2], vec![1.0, f32::INFINITY]).unwrap()
        )));
        assert!(!b.contains(&Value::U8(
            ArrayD::from_shape_vec(vec![2], vec![1, 2]).unwrap()
        )));
    }
}
