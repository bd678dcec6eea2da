//! The list of intersectors, written once: [`intersectors!`] holds one row per ray/triangle test
//! (its variant, its `KdrIntersector` value and C name, its record type), and everything that
//! names every intersector is generated from it: [`Intersector`] with its `ALL`, `from_u32` and
//! `name`, the per-intersector record arrays ([`Records`], matched by [`with_records!`] and made
//! by [`records_for!`]), and the C enum's checks in `ffi`. A new test is its kernel file, its
//! record type and one row here; the C enum `KdrIntersector` (written out for cbindgen) is
//! checked against the rows at compile time and against the header by `tests/intersectors.rs`.

/// The table: calls `$cb!` with `($($args)*)` and then every row,
/// `$(#[doc])* Variant = C value, C enumerator, record type;`, in `KdrIntersector` order.
macro_rules! intersectors {
    ($($cb:ident)::+ ! ($($args:tt)*)) => {
        $($cb)::+! { ($($args)*)
            /// The paper's TriAccel test (Plücker/barycentric hybrid, aperture test before the
            /// division), 48 bytes per triangle, with the axis-aligned path. Default.
            #[default]
            TriaccelPluecker = 0, KDR_INTERSECTOR_TRIACCEL_PLUECKER, $crate::geometry::TriAccel;
            /// Woop, Benthin and Wald 2013: no ray passes through a shared edge or vertex of a
            /// closed mesh; t accurate to a few ulps far from the origin. 44 bytes per triangle
            /// (the vertices) and a per-ray shear.
            Watertight = 1, KDR_INTERSECTOR_WATERTIGHT, $crate::geometry::TriVerts;
            /// Möller and Trumbore 1997, no epsilon; 44 bytes per triangle (a vertex and two
            /// edges).
            MollerTrumbore = 2, KDR_INTERSECTOR_MOLLER_TRUMBORE, $crate::geometry::TriEdges;
            /// Wald 2004's projection test (distance test first) on its own 48-byte TriAccel.
            TriaccelProjection = 3, KDR_INTERSECTOR_TRIACCEL_PROJECTION,
                $crate::geometry::ProjAccel;
        }
    };
}
pub(crate) use intersectors;

/// [`Intersector`] and [`Records`] from the rows.
macro_rules! define {
    (() $($(#[$doc:meta])* $v:ident = $n:literal, $c:ident, $r:ty;)*) => {
        /// The ray/triangle test a scene is built for. Every one runs in every path (single,
        /// packet, stream) and width; they differ in speed, memory and where they fail, which
        /// the accuracy lab measures (`cargo bench --bench accuracy`, README "Accuracy"): choose
        /// [`Watertight`] when a ray lost through a shared edge would show (closed meshes seen
        /// from inside, refraction, path tracing, geometry far from the origin); the others are
        /// faster for primary rays and hard shadows, where such a pixel is rare and isolated.
        ///
        /// [`Watertight`]: Intersector::Watertight
        #[repr(u32)]
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
        pub enum Intersector {
            $($(#[$doc])* $v = $n,)*
        }

        impl Intersector {
            /// Every intersector, in `KdrIntersector` order.
            pub const ALL: [Intersector; [$($n),*].len()] = [$(Intersector::$v),*];

            /// The intersector with this `KdrIntersector` value, `None` for any other number.
            ///
            /// ```
            /// use kdray::Intersector;
            /// assert_eq!(Intersector::from_u32(1), Some(Intersector::Watertight));
            /// assert_eq!(Intersector::from_u32(4), None);
            /// ```
            pub fn from_u32(x: u32) -> Option<Intersector> {
                match x {
                    $($n => Some(Intersector::$v),)*
                    _ => None,
                }
            }

            /// The name of the C enum value without its `KDR_INTERSECTOR_` prefix, as messages
            /// say it.
            ///
            /// ```
            /// assert_eq!(kdray::Intersector::default().name(), "TRIACCEL_PLUECKER");
            /// ```
            pub fn name(self) -> &'static str {
                let c = match self {
                    $(Intersector::$v => stringify!($c),)*
                };
                &c["KDR_INTERSECTOR_".len()..]
            }

            /// Bytes of one triangle's record for this test (what `SceneInfo::bytes_triangles`
            /// counts per valid triangle).
            #[doc(hidden)]
            pub fn record_bytes(self) -> usize {
                match self {
                    $(Intersector::$v => std::mem::size_of::<$r>(),)*
                }
            }

            /// Records a single ray tests at once in a wide-BVH leaf, and so the size of the
            /// blocks its records are stored in ([`crate::kernels::Primitive::LEAF_BLOCK`]).
            #[doc(hidden)]
            pub fn leaf_block(self) -> usize {
                use $crate::kernels::Primitive;
                match self {
                    $(Intersector::$v => <$r>::LEAF_BLOCK,)*
                }
            }
        }

        /// Triangles precomputed into one intersector's records: one array, of its type.
        #[derive(Debug)]
        pub(crate) enum Records {
            $($v($crate::kernels::Blocks<$r>),)*
        }

        $(
            impl From<$crate::kernels::Blocks<$r>> for Records {
                fn from(r: $crate::kernels::Blocks<$r>) -> Records {
                    Records::$v(r)
                }
            }
        )*
    };
}
intersectors!(define!());

/// The arms of [`with_records!`].
macro_rules! records_arms {
    (($x:expr, $p:ident => $body:expr)
     $($(#[$doc:meta])* $v:ident = $n:literal, $c:ident, $r:ty;)*) => {
        match $x {
            $($crate::kernels::intersector::Records::$v($p) => $body,)*
        }
    };
}
pub(crate) use records_arms;

/// `$body` with `$p` bound to the records of `$x` (a `&Records` or `&mut Records`), instantiated
/// for each record type: one match per call, then generic code over that intersector's type.
macro_rules! with_records {
    ($x:expr, $p:ident => $body:expr) => {
        $crate::kernels::intersector::intersectors!(
            $crate::kernels::intersector::records_arms!($x, $p => $body)
        )
    };
}
pub(crate) use with_records;

/// The arms of [`records_for!`].
macro_rules! records_for_arms {
    (($k:expr, $P:ident => $body:expr)
     $($(#[$doc:meta])* $v:ident = $n:literal, $c:ident, $r:ty;)*) => {
        match $k {
            $($crate::kernels::intersector::Intersector::$v => {
                type $P = $r;
                $body
            })*
        }
    };
}
pub(crate) use records_for_arms;

/// `$body` with the type `$P` naming the record type of intersector `$k`: where the records are
/// made (`$body` then typically ends in `.into()`, a [`Records`]).
macro_rules! records_for {
    ($k:expr, $P:ident => $body:expr) => {
        $crate::kernels::intersector::intersectors!(
            $crate::kernels::intersector::records_for_arms!($k, $P => $body)
        )
    };
}
pub(crate) use records_for;
