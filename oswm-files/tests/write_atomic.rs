//! What `write_atomic` replaces, and what it leaves behind when it cannot write.

use oswm_files::write_atomic;
use std::path::Path;

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("oswm-atomic-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn a_regular_file_is_replaced_and_a_symlink_written_through() {
    let d = scratch("link");
    let target = d.join("target.bin");
    write_atomic(&target, b"old").unwrap();
    write_atomic(&target, b"new").unwrap();
    assert_eq!(std::fs::read(&target).unwrap(), b"new");
    let link = d.join("link.bin");
    std::os::unix::fs::symlink("target.bin", &link).unwrap();
    write_atomic(&link, b"through").unwrap();
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(std::fs::read(&target).unwrap(), b"through");
    assert_eq!(entries(&d), ["link.bin", "target.bin"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn directories_fifos_and_devices_are_refused_untouched() {
    let d = scratch("special");
    let sub = d.join("sub");
    std::fs::create_dir(&sub).unwrap();
    let err = write_atomic(&sub, b"x").unwrap_err();
    assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput, "{err}");
    assert!(sub.is_dir());
    let fifo = d.join("fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path; mkfifo only creates a file system entry.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let err = write_atomic(&fifo, b"x").unwrap_err();
    assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput, "{err}");
    let link = d.join("to-null");
    std::os::unix::fs::symlink("/dev/null", &link).unwrap();
    assert!(write_atomic(&link, b"x").is_err());
    assert!(Path::new("/dev/null").exists());
    assert_eq!(entries(&d), ["fifo", "sub", "to-null"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_failed_write_leaves_no_temporary_file_and_the_old_file_intact() {
    let d = scratch("fail");
    let file = d.join("model.bin");
    write_atomic(&file, b"old").unwrap();
    // A file-size limit makes the write itself fail (EFBIG), as a full disk would, after
    // the temporary file exists. Every other test of this binary writes under 1 KiB.
    // SAFETY: plain libc calls with valid arguments; SIGXFSZ ignored so that the write
    // returns an error instead of ending the process.
    let old = unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
        let mut old = std::mem::zeroed::<libc::rlimit>();
        libc::getrlimit(libc::RLIMIT_FSIZE, &mut old);
        let small = libc::rlimit {
            rlim_cur: 1024,
            rlim_max: old.rlim_max,
        };
        libc::setrlimit(libc::RLIMIT_FSIZE, &small);
        old
    };
    let result = write_atomic(&file, &vec![7u8; 1 << 16]);
    // SAFETY: restores the limit read above.
    unsafe { libc::setrlimit(libc::RLIMIT_FSIZE, &old) };
    assert!(result.is_err());
    assert_eq!(std::fs::read(&file).unwrap(), b"old");
    // A directory that does not exist: the temporary file cannot even be made.
    assert!(write_atomic(&d.join("missing/file.bin"), b"x").is_err());
    assert_eq!(entries(&d), ["model.bin"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_loop_of_links_is_refused_and_left_as_it_was() {
    let dir = scratch("loop");
    let (a, b) = (dir.join("a"), dir.join("b"));
    std::os::unix::fs::symlink("b", &a).unwrap();
    std::os::unix::fs::symlink("a", &b).unwrap();
    let err = write_atomic(&a, b"new").unwrap_err();
    assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput, "{err}");
    assert!(err.to_string().contains("loop of symbolic links"), "{err}");
    for link in [&a, &b] {
        assert!(std::fs::symlink_metadata(link)
            .unwrap()
            .file_type()
            .is_symlink());
    }
    assert_eq!(entries(&dir), ["a", "b"], "a temporary file was left");
    // A chain that ends in a missing name still creates it (a dangling link's target).
    let (c, d) = (dir.join("c"), dir.join("d"));
    std::os::unix::fs::symlink("d", &c).unwrap();
    write_atomic(&c, b"made").unwrap();
    assert_eq!(std::fs::read(&d).unwrap(), b"made");
    assert!(std::fs::symlink_metadata(&c)
        .unwrap()
        .file_type()
        .is_symlink());
    std::fs::remove_dir_all(&dir).unwrap();
}
