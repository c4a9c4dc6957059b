//! numpy values in msgpack, as `openpi_client/msgpack_numpy.py` writes them: an array is a map
//! `{b"__ndarray__": true, b"data": <bytes, C order>, b"dtype": "<f4", b"shape": [..]}` and a
//! numpy scalar `{b"__npgeneric__": true, b"data": <value>, b"dtype": "<f8"}`. The keys are
//! msgpack *binary* strings; they are written that way, and read whether binary or text.
use crate::error::{Result, ServeError};
use rmpv::Value;

/// The byte order of a numpy dtype (`<`, `>`, `|`, or `=` for the machine's).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ByteOrder {
    /// `<`.
    Little,
    /// `>`.
    Big,
    /// `|`: one-byte types.
    NotApplicable,
}

/// The kind of a numpy dtype.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// `b`: bool.
    Bool,
    /// `u`: unsigned integer.
    Unsigned,
    /// `i`: signed integer.
    Signed,
    /// `f`: IEEE float.
    Float,
}

/// A numpy dtype string (`dtype.str`), for the kinds handoff reads: `|u1`, `<f4`, `>i8` ...
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dtype {
    /// Byte order.
    pub order: ByteOrder,
    /// Kind.
    pub kind: Kind,
    /// Bytes per element.
    pub size: usize,
}

impl Dtype {
    /// `|u1`: images.
    pub const U8: Dtype = Dtype {
        order: ByteOrder::NotApplicable,
        kind: Kind::Unsigned,
        size: 1,
    };
    /// `<f4`: actions.
    pub const F32: Dtype = Dtype {
        order: ByteOrder::Little,
        kind: Kind::Float,
        size: 4,
    };

    /// `<f8`: plain Python floats as numpy scalars.
    pub const F64: Dtype = Dtype {
        order: ByteOrder::Little,
        kind: Kind::Float,
        size: 8,
    };

    /// Parses a dtype string; refuses kinds and sizes handoff does not read (`<f2`, `|V8`, `<U3`...).
    pub fn parse(text: &str) -> Result<Dtype, String> {
        let (order, rest) = match text.chars().next() {
            Some('<') => (ByteOrder::Little, &text[1..]),
            Some('>') => (ByteOrder::Big, &text[1..]),
            Some('|') => (ByteOrder::NotApplicable, &text[1..]),
            Some('=') => (native_order(), &text[1..]),
            _ => (native_order(), text),
        };
        let kind = match rest.chars().next() {
            Some('b') => Kind::Bool,
            Some('u') => Kind::Unsigned,
            Some('i') => Kind::Signed,
            Some('f') => Kind::Float,
            _ => {
                return Err(format!(
                    "dtype {text:?} is not a bool, integer or float type"
                ))
            }
        };
        let size: usize = rest[1..]
            .parse()
            .map_err(|_| format!("dtype {text:?} has no element size"))?;
        let order = match (order, size) {
            (_, 1) => ByteOrder::NotApplicable,
            (ByteOrder::NotApplicable, _) => {
                return Err(format!("dtype {text:?}: `|` is for one-byte types"))
            }
            (order, _) => order,
        };
        let known = match kind {
            Kind::Bool => size == 1,
            Kind::Unsigned | Kind::Signed => matches!(size, 1 | 2 | 4 | 8),
            Kind::Float => matches!(size, 4 | 8),
        };
        match known {
            true => Ok(Dtype { order, kind, size }),
            false => Err(format!("dtype {text:?} is not supported")),
        }
    }

    /// The dtype string numpy writes (`|u1`, `<f4`).
    pub fn as_numpy(&self) -> String {
        let order = match (self.size, self.order) {
            (1, _) | (_, ByteOrder::NotApplicable) => '|',
            (_, ByteOrder::Little) => '<',
            (_, ByteOrder::Big) => '>',
        };
        let kind = match self.kind {
            Kind::Bool => 'b',
            Kind::Unsigned => 'u',
            Kind::Signed => 'i',
            Kind::Float => 'f',
        };
        format!("{order}{kind}{}", self.size)
    }

    /// Element `bytes` (exactly `size` long) as f64.
    fn element(&self, bytes: &[u8]) -> f64 {
        debug_assert_eq!(bytes.len(), self.size);
        let mut le = [0u8; 8];
        le[..self.size].copy_from_slice(bytes);
        if self.order == ByteOrder::Big {
            le[..self.size].reverse();
        }
        let bits = u64::from_le_bytes(le);
        match (self.kind, self.size) {
            (Kind::Float, 4) => f32::from_bits(bits as u32) as f64,
            (Kind::Float, _) => f64::from_bits(bits),
            (Kind::Signed, n) => sign_extend(bits, n) as f64,
            (Kind::Unsigned | Kind::Bool, _) => bits as f64,
        }
    }
}

fn sign_extend(bits: u64, bytes: usize) -> i64 {
    let shift = 64 - 8 * bytes as u32;
    ((bits << shift) as i64) >> shift
}

fn native_order() -> ByteOrder {
    match cfg!(target_endian = "little") {
        true => ByteOrder::Little,
        false => ByteOrder::Big,
    }
}

/// A numpy array as it travels: dtype, shape and the C-order bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct NdArray {
    /// The element type.
    pub dtype: Dtype,
    /// The shape.
    pub shape: Vec<usize>,
    /// `product(shape) * dtype.size` bytes, C order.
    pub data: Vec<u8>,
}

impl NdArray {
    /// A `<f4` array.
    pub fn f32(shape: Vec<usize>, values: &[f32]) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            values.len(),
            "shape vs values"
        );
        let data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        NdArray {
            dtype: Dtype::F32,
            shape,
            data,
        }
    }

    /// A `|u1` array.
    pub fn u8(shape: Vec<usize>, data: Vec<u8>) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "shape vs bytes"
        );
        NdArray {
            dtype: Dtype::U8,
            shape,
            data,
        }
    }

    /// Every element as f64, in C order.
    pub fn to_f64(&self) -> Vec<f64> {
        self.data
            .chunks_exact(self.dtype.size)
            .map(|b| self.dtype.element(b))
            .collect()
    }

    /// The msgpack map of this array (binary keys).
    pub fn to_value(&self) -> Value {
        let shape = self.shape.iter().map(|&n| Value::from(n as u64)).collect();
        Value::Map(vec![
            (key("__ndarray__"), Value::Boolean(true)),
            (key("data"), Value::Binary(self.data.clone())),
            (key("dtype"), Value::from(self.dtype.as_numpy())),
            (key("shape"), Value::Array(shape)),
        ])
    }

    /// Reads the array map `value`; `field` names it in errors.
    pub fn from_value(value: &Value, field: &str) -> Result<Self> {
        let entries = ndarray_entries(value)
            .ok_or_else(|| ServeError::message(field, "is not a numpy array"))?;
        let text = |name: &str| entry(entries, name, field);
        let dtype = match text("dtype")? {
            Value::String(s) => s.as_str().map(Dtype::parse),
            _ => None,
        };
        let dtype = dtype
            .ok_or_else(|| ServeError::message(field, "dtype is not a string"))?
            .map_err(|reason| ServeError::message(field, reason))?;
        let shape = shape(text("shape")?, field)?;
        let data = match text("data")? {
            Value::Binary(b) => b.clone(),
            _ => return Err(ServeError::message(field, "data is not bytes")),
        };
        let elements = shape
            .iter()
            .try_fold(1usize, |n, &d| n.checked_mul(d))
            .and_then(|n| n.checked_mul(dtype.size));
        if elements != Some(data.len()) {
            return Err(ServeError::message(
                field,
                format!(
                    "{} data bytes do not fill shape {shape:?} of {}",
                    data.len(),
                    dtype.as_numpy()
                ),
            ));
        }
        Ok(NdArray { dtype, shape, data })
    }
}

/// A numpy scalar (`np.float32(1.0)`) map: `{__npgeneric__: true, data, dtype}`.
pub fn scalar_value(value: Value, dtype: Dtype) -> Value {
    Value::Map(vec![
        (key("__npgeneric__"), Value::Boolean(true)),
        (key("data"), value),
        (key("dtype"), Value::from(dtype.as_numpy())),
    ])
}

/// A number sent as a msgpack number, a numpy scalar or a one-element numpy array.
pub fn number(value: &Value, field: &str) -> Result<f64> {
    if let Some(v) = plain_number(value) {
        return Ok(v);
    }
    if let Some(entries) = marked(value, "__npgeneric__") {
        return plain_number(entry(entries, "data", field)?)
            .ok_or_else(|| ServeError::message(field, "numpy scalar data is not a number"));
    }
    if ndarray_entries(value).is_some() {
        let array = NdArray::from_value(value, field)?;
        return match array.to_f64().as_slice() {
            [v] => Ok(*v),
            _ => Err(ServeError::message(
                field,
                format!("holds shape {:?}, not one number", array.shape),
            )),
        };
    }
    Err(ServeError::message(field, "is not a number"))
}

fn plain_number(value: &Value) -> Option<f64> {
    match value {
        Value::F32(v) => Some(*v as f64),
        Value::F64(v) => Some(*v),
        Value::Integer(i) => i
            .as_i64()
            .map(|v| v as f64)
            .or(i.as_u64().map(|v| v as f64)),
        _ => None,
    }
}

fn shape(value: &Value, field: &str) -> Result<Vec<usize>> {
    let dims = match value {
        Value::Array(dims) => dims,
        _ => return Err(ServeError::message(field, "shape is not a list")),
    };
    dims.iter()
        .map(|d| d.as_u64().and_then(|d| usize::try_from(d).ok()))
        .collect::<Option<Vec<usize>>>()
        .ok_or_else(|| ServeError::message(field, "shape holds a non-integer or negative size"))
}

/// A binary key, as msgpack_numpy writes them.
fn key(name: &str) -> Value {
    Value::Binary(name.as_bytes().to_vec())
}

/// The bytes of a binary or text key.
pub(crate) fn key_bytes(value: &Value) -> Option<&[u8]> {
    match value {
        Value::Binary(b) => Some(b),
        Value::String(s) => s.as_str().map(str::as_bytes),
        _ => None,
    }
}

pub(crate) fn lookup<'a>(entries: &'a [(Value, Value)], name: &str) -> Option<&'a Value> {
    entries
        .iter()
        .find(|(k, _)| key_bytes(k) == Some(name.as_bytes()))
        .map(|(_, v)| v)
}

fn entry<'a>(entries: &'a [(Value, Value)], name: &str, field: &str) -> Result<&'a Value> {
    lookup(entries, name).ok_or_else(|| ServeError::message(field, format!("has no `{name}`")))
}

fn marked<'a>(value: &'a Value, marker: &str) -> Option<&'a [(Value, Value)]> {
    let entries = value.as_map()?;
    matches!(lookup(entries, marker), Some(Value::Boolean(true))).then_some(entries.as_slice())
}

fn ndarray_entries(value: &Value) -> Option<&[(Value, Value)]> {
    marked(value, "__ndarray__")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dtypes_parse_and_print_as_numpy_does() {
        for text in ["|u1", "<f4", ">f8", "<i2", "|b1", "<u8"] {
            assert_eq!(Dtype::parse(text).unwrap().as_numpy(), text);
        }
        assert_eq!(Dtype::parse("u1").unwrap(), Dtype::U8);
        for bad in ["<f2", "|V8", "<U3", "O", "", "<f", "<c8", "|u3", "|f4"] {
            assert!(Dtype::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn elements_decode_in_their_byte_order() {
        let le = Dtype::parse("<i2").unwrap();
        let be = Dtype::parse(">i2").unwrap();
        assert_eq!(le.element(&(-3i16).to_le_bytes()), -3.0);
        assert_eq!(be.element(&(-3i16).to_be_bytes()), -3.0);
        let f = Dtype::parse(">f8").unwrap();
        assert_eq!(f.element(&0.25f64.to_be_bytes()), 0.25);
    }

    #[test]
    fn an_array_round_trips_with_binary_keys() {
        let array = NdArray::f32(vec![1, 3], &[0.5, -1.0, 2.0]);
        let value = array.to_value();
        let keys: Vec<_> = value.as_map().unwrap().iter().map(|(k, _)| k).collect();
        assert!(keys.iter().all(|k| matches!(k, Value::Binary(_))));
        assert_eq!(NdArray::from_value(&value, "x").unwrap(), array);
        assert_eq!(array.to_f64(), [0.5, -1.0, 2.0]);
    }

    #[test]
    fn an_array_whose_bytes_do_not_fill_its_shape_is_refused() {
        let mut array = NdArray::u8(vec![2, 2], vec![1, 2, 3, 4]);
        array.shape = vec![3, 2];
        let err = NdArray::from_value(&array.to_value(), "img").unwrap_err();
        assert!(err.to_string().contains("do not fill shape"), "{err}");
        array.shape = vec![usize::MAX, 4];
        assert!(NdArray::from_value(&array.to_value(), "img").is_err());
    }

    #[test]
    fn numbers_come_plain_as_numpy_scalars_or_one_element_arrays() {
        let scalar = scalar_value(Value::F64(-1.0), Dtype::parse("<f8").unwrap());
        assert_eq!(number(&scalar, "g").unwrap(), -1.0);
        assert_eq!(number(&Value::from(1), "g").unwrap(), 1.0);
        let array = NdArray::f32(vec![1], &[0.5]).to_value();
        assert_eq!(number(&array, "g").unwrap(), 0.5);
        let two = NdArray::f32(vec![2], &[0.5, 0.5]).to_value();
        assert!(number(&two, "g").is_err());
        assert!(number(&Value::from("1"), "g").is_err());
    }
}
