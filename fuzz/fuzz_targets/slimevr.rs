#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ultrapose::fuzz_targets::slimevr(data));
