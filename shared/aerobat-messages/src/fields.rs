//! Layout introspection: the fields of each payload struct as Rust lays them out (name,
//! ROS 2 type, byte offset, byte size). The tests compare it with the CDR layout that
//! [`crate::schema`] computes from the schema text, so the two cannot drift apart; the
//! recorder can use it to decode a payload field by field.

/// The ROS 2 `.msg` type of a Rust field type.
pub trait RosType {
    /// The type as written in a `.msg` file: `float64`, `uint8`, `float64[4]`,
    /// `aerobat_msgs/Header`, `aerobat_msgs/TrajectorySegment[64]`. Nested Rust arrays
    /// flatten row-major (`[[f64; 10]; 4]` is `float64[40]`): `.msg` has no
    /// multi-dimensional arrays and the bytes are the same.
    fn ros_type() -> String;
}

macro_rules! prim {
    ($($t:ty => $n:literal),* $(,)?) => {
        $(impl RosType for $t {
            fn ros_type() -> String {
                $n.to_string()
            }
        })*
    };
}
prim!(f64 => "float64", f32 => "float32", u64 => "uint64", i64 => "int64", u32 => "uint32",
      i32 => "int32", u16 => "uint16", i16 => "int16", u8 => "uint8", i8 => "int8");

impl<T: RosType, const N: usize> RosType for [T; N] {
    fn ros_type() -> String {
        let inner = T::ros_type();
        // Flatten nested fixed arrays: T = "float64[10]" and N = 4 give "float64[40]".
        if let Some(open) = inner.rfind('[') {
            if let Ok(m) = inner[open + 1..inner.len() - 1].parse::<usize>() {
                return format!("{}[{}]", &inner[..open], m * N);
            }
        }
        format!("{inner}[{N}]")
    }
}

/// One field of a payload struct as Rust lays it out.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    /// Field name (the same in the Rust struct and in the schema).
    pub name: &'static str,
    /// ROS 2 type ([`RosType::ros_type`]).
    pub ros_type: String,
    /// Byte offset from the start of the struct.
    pub offset: usize,
    /// Byte size.
    pub size: usize,
}

/// A struct whose fields can be listed ([`Field`]), in declaration order.
pub trait Fields: Sized {
    /// The ROS 2 message name without package (`"Imu"`), as in `aerobat_msgs/Imu`.
    const ROS_NAME: &'static str;
    /// The fields in declaration order.
    fn fields() -> Vec<Field>;
}

#[doc(hidden)]
pub fn field_info<S, F: RosType>(_: fn(&S) -> &F) -> (String, usize) {
    (F::ros_type(), core::mem::size_of::<F>())
}

/// Implements [`Fields`] and [`RosType`] for a struct from its field names.
macro_rules! impl_fields {
    ($t:ident, $ros:literal { $($f:ident),* $(,)? }) => {
        impl $crate::fields::Fields for $t {
            const ROS_NAME: &'static str = $ros;
            fn fields() -> Vec<$crate::fields::Field> {
                vec![$({
                    let (ros_type, size) = $crate::fields::field_info(|s: &$t| &s.$f);
                    $crate::fields::Field {
                        name: stringify!($f),
                        ros_type,
                        offset: core::mem::offset_of!($t, $f),
                        size,
                    }
                }),*]
            }
        }
        impl $crate::fields::RosType for $t {
            fn ros_type() -> String {
                concat!("aerobat_msgs/", $ros).to_string()
            }
        }
    };
}
pub(crate) use impl_fields;

/// The fields of the payload type of `topic` (an iceoryx2 service name of
/// [`crate::TOPICS`]), or `None` for an unknown topic.
pub fn of_topic(topic: &str) -> Option<Vec<Field>> {
    struct Of(Option<Vec<Field>>);
    impl crate::TypeVisitor for Of {
        fn visit<T: crate::BusMessage + Fields>(&mut self) {
            self.0 = Some(T::fields());
        }
    }
    let mut of = Of(None);
    crate::visit_topic(topic, &mut of);
    of.0
}
