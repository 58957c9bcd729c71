//! Reading and writing `*.body.safetensors` files (docs/FORMAT.md section 1).
