use super::*;

#[cfg(target_arch = "x86_64")]
#[test]
fn avx512_bf16_rounding_matches_round_bf16() {
    if !Isa::Avx512.is_available() {
        return;
    }
    let mut values = vec![
        0.0f32,
        -0.0,
        1.0,
        f32::MAX,
        f32::MIN,
        f32::MIN_POSITIVE,
        1e-40,
        -1e-45,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        -f32::NAN,
        f32::from_bits(0x7f80_0001),
        f32::from_bits(0xff81_2345),
        f32::from_bits(0x3f80_8000),
        f32::from_bits(0x3f81_8000),
        f32::from_bits(0x3f80_8001),
        f32::from_bits(0x3f80_7fff),
        f32::from_bits(0x7f7f_8000),
    ];
    let mut x = 0x1234_5678u32;
    while values.len() % 16 != 0 || values.len() < 4096 {
        x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        values.push(f32::from_bits(x));
    }
    for chunk in values.chunks_exact(16) {
        let mut got = [0.0f32; 16];
        // SAFETY: the features were detected above; 16 values are read and written.
        unsafe {
            use core::arch::x86_64::*;
            let v = avx512::round_bf16_lanes(_mm512_loadu_ps(chunk.as_ptr()));
            _mm512_storeu_ps(got.as_mut_ptr(), v);
        }
        for (g, &v) in got.iter().zip(chunk) {
            assert_eq!(g.to_bits(), round_bf16(v).to_bits(), "{v:e} ({:#010x})", v.to_bits());
        }
    }
}

/// The kernels' borrowed layouts accept what the decoder builds and refuse every out-of-range
/// piece the SIMD kernels would read through without bounds checks.
#[test]
fn row_layouts_refuse_out_of_range_parts() {
    let g = |degree, start, end, first| RowGroup { degree, start, end, first };
    let (order, groups) = ([1u32, 0], [g(1, 0, 2, 0)]);
    let (offs, vals) = ([0u32, 16], [0.5f32, 0.5]);
    assert!(ChebRows::new(2, &order, &groups, &offs, &vals).is_ok());
    assert!(ChebRows::new(0, &[], &[], &[], &[]).is_ok());
    let bad_groups = [[g(1, 0, 1, 0)], [g(1, 1, 2, 0)], [g(1, 0, 2, 1)], [g(2, 0, 2, 0)]];
    for groups in &bad_groups {
        assert!(ChebRows::new(2, &order, groups, &offs, &vals).is_err(), "{groups:?}");
    }
    for order in [&[0u32, 0][..], &[0, 2], &[0], &[0, 1, 1]] {
        assert!(ChebRows::new(2, order, &groups, &offs, &vals).is_err(), "{order:?}");
    }
    for offs in [[0u32, 32], [0, 8], [0, u32::MAX]] {
        assert!(ChebRows::new(2, &order, &groups, &offs, &vals).is_err(), "{offs:?}");
    }
    assert!(ChebRows::new(2, &order, &groups, &offs, &vals[..1]).is_err());

    assert!(UpRows::new(2, 2, 1, &offs, &vals).is_ok());
    assert!(UpRows::new(0, 0, 3, &[], &[]).is_ok());
    assert!(UpRows::new(2, 1, 1, &offs, &vals).is_err());
    assert!(UpRows::new(2, 2, 2, &offs, &vals).is_err());
    assert!(UpRows::new(2, 2, 1, &[0, 17], &vals).is_err());
    assert!(UpRows::new(2, 2, 1, &offs, &vals[..1]).is_err());
    assert!(UpRows::new(usize::MAX, 2, 2, &offs, &vals).is_err());
}
