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

#[test]
fn layouts_refuse_malformed_structure() {
    let good = Csr {
        rows: 2,
        cols: 2,
        indptr: vec![0, 1, 2],
        indices: vec![1, 0],
        values: vec![0.5, 0.5],
    };
    let op = ChebOperator::from_csr(&good).unwrap();
    assert!(UpsampleOperator::new(&op, &good).is_ok());
    let broken = [
        Csr { indptr: vec![0, 2, 1], ..good.clone() },
        Csr { indptr: vec![1, 1, 2], ..good.clone() },
        Csr { indptr: vec![0, 2], ..good.clone() },
        Csr { indices: vec![1], ..good.clone() },
    ];
    for m in &broken {
        let op_err = ChebOperator::from_csr(m).err().map(|e| e.to_string());
        let up_err = UpsampleOperator::new(&op, m).err().map(|e| e.to_string());
        for err in [op_err, up_err] {
            assert!(err.unwrap_or_default().contains("malformed CSR structure"), "{m:?}");
        }
    }
}

#[test]
fn row_offsets_fit_u32_exactly() {
    let last = u32::MAX as usize / ROW_UNIT;
    assert!(row_offsets_fit(0) && row_offsets_fit(6890) && row_offsets_fit(last));
    assert!(!row_offsets_fit(last + 1) && !row_offsets_fit(usize::MAX));
    assert_eq!(row_offsets(&[0, 1, last as u32]), [0, 16, (last * ROW_UNIT) as u32]);
}
