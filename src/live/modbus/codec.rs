//! Register values: the data types a register map names and their word orders
//! (docs/modbus.md). A register is 16 bits sent high byte first (the Modbus standard);
//! a value of several registers is sent most significant word first (`big`) or least
//! significant word first (`little`, the "word-swapped" order of many devices).

use serde::Deserialize;

/// A value's type in the device's registers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum DataType {
    Int16,
    Uint16,
    Int32,
    Uint32,
    Float32,
    Float64,
}

impl DataType {
    pub(crate) const ALL: [DataType; 6] = [
        DataType::Int16,
        DataType::Uint16,
        DataType::Int32,
        DataType::Uint32,
        DataType::Float32,
        DataType::Float64,
    ];

    /// Registers (16-bit words) one value takes.
    pub(crate) fn words(self) -> u16 {
        match self {
            DataType::Int16 | DataType::Uint16 => 1,
            DataType::Int32 | DataType::Uint32 | DataType::Float32 => 2,
            DataType::Float64 => 4,
        }
    }

    pub(crate) fn name(self) -> &'static str {
        match self {
            DataType::Int16 => "int16",
            DataType::Uint16 => "uint16",
            DataType::Int32 => "int32",
            DataType::Uint32 => "uint32",
            DataType::Float32 => "float32",
            DataType::Float64 => "float64",
        }
    }
}

/// The order of a multi-register value's words.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum WordOrder {
    /// Most significant word first.
    #[default]
    Big,
    /// Least significant word first.
    Little,
}

impl WordOrder {
    pub(crate) fn name(self) -> &'static str {
        match self {
            WordOrder::Big => "big",
            WordOrder::Little => "little",
        }
    }
}

/// The value in `words` (exactly `ty.words()` of them) as a number, before scale and
/// offset. Every type converts to f64 exactly (a float32 widens; integers are at most 32
/// bits).
pub(crate) fn decode(words: &[u16], ty: DataType, order: WordOrder) -> f64 {
    debug_assert_eq!(words.len(), usize::from(ty.words()));
    let mut bits: u64 = 0;
    let n = words.len();
    for i in 0..n {
        // `big`: the first word is the most significant.
        let w = match order {
            WordOrder::Big => words[i],
            WordOrder::Little => words[n - 1 - i],
        };
        bits = (bits << 16) | u64::from(w);
    }
    match ty {
        DataType::Int16 => f64::from(bits as u16 as i16),
        DataType::Uint16 => f64::from(bits as u16),
        DataType::Int32 => f64::from(bits as u32 as i32),
        DataType::Uint32 => f64::from(bits as u32),
        DataType::Float32 => f64::from(f32::from_bits(bits as u32)),
        DataType::Float64 => f64::from_bits(bits),
    }
}

/// The registers that hold `value` (the inverse of `decode` where the value is
/// representable; integers saturate at their range). For the tests.
#[cfg(test)]
pub(crate) fn encode(value: f64, ty: DataType, order: WordOrder) -> Vec<u16> {
    let bits: u64 = match ty {
        DataType::Int16 => u64::from(value as i16 as u16),
        DataType::Uint16 => u64::from(value as u16),
        DataType::Int32 => u64::from(value as i32 as u32),
        DataType::Uint32 => u64::from(value as u32),
        DataType::Float32 => u64::from((value as f32).to_bits()),
        DataType::Float64 => value.to_bits(),
    };
    let n = usize::from(ty.words());
    let mut words: Vec<u16> = (0..n)
        .map(|i| (bits >> (16 * (n - 1 - i))) as u16)
        .collect();
    if order == WordOrder::Little {
        words.reverse();
    }
    words
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_register_images_decode() {
        // Images written by hand from the IEEE 754 and two's complement definitions.
        let f = decode(&[0x3F80, 0x0000], DataType::Float32, WordOrder::Big);
        assert_eq!(f, 1.0);
        let f = decode(&[0x0000, 0x3F80], DataType::Float32, WordOrder::Little);
        assert_eq!(f, 1.0);
        let d = decode(&[0xC000, 0, 0, 0], DataType::Float64, WordOrder::Big);
        assert_eq!(d, -2.0);
        assert_eq!(decode(&[0xFFFF], DataType::Int16, WordOrder::Big), -1.0);
        assert_eq!(decode(&[0xFFFF], DataType::Uint16, WordOrder::Big), 65535.0);
        assert_eq!(
            decode(&[0xFFFF, 0xFFFE], DataType::Int32, WordOrder::Big),
            -2.0
        );
        assert_eq!(
            decode(&[0xFFFE, 0xFFFF], DataType::Int32, WordOrder::Little),
            -2.0
        );
        assert_eq!(
            decode(&[0x0001, 0x0000], DataType::Uint32, WordOrder::Big),
            65536.0
        );
    }

    #[test]
    fn every_type_and_order_round_trips() {
        let values: [f64; 8] = [0.0, 1.0, -1.0, 1234.0, -32768.0, 32767.0, 0.1, -9.80665e3];
        for ty in DataType::ALL {
            for order in [WordOrder::Big, WordOrder::Little] {
                for v in values {
                    let representable = match ty {
                        DataType::Int16 => v.fract() == 0.0 && (-32768.0..=32767.0).contains(&v),
                        DataType::Uint16 => v.fract() == 0.0 && (0.0..=65535.0).contains(&v),
                        DataType::Int32 => v.fract() == 0.0,
                        DataType::Uint32 => v.fract() == 0.0 && v >= 0.0,
                        DataType::Float32 => f64::from(v as f32) == v,
                        DataType::Float64 => true,
                    };
                    if !representable {
                        continue;
                    }
                    let w = encode(v, ty, order);
                    assert_eq!(w.len(), usize::from(ty.words()));
                    assert_eq!(
                        decode(&w, ty, order).to_bits(),
                        v.to_bits(),
                        "{ty:?} {order:?} {v}"
                    );
                }
            }
        }
    }
}
