//! Which input a command's output would replace: the same file through another path or a
//! link is found, a new file or another file is not.

use oswm_files::output_among_inputs;

#[test]
fn the_same_file_by_any_path_is_found_and_others_are_not() {
    let d = std::env::temp_dir().join(format!("oswm-among-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("sub")).unwrap();
    let (a, b) = (d.join("a"), d.join("b"));
    std::fs::write(&a, b"a").unwrap();
    std::fs::write(&b, b"b").unwrap();
    let inputs = [a.as_path(), b.as_path()];
    assert_eq!(output_among_inputs(&a, &inputs), Some(a.as_path()));
    // Another spelling of b's path.
    let other = d.join("sub").join("..").join("b");
    assert_eq!(output_among_inputs(&other, &inputs), Some(b.as_path()));
    // A link to a replaces a.
    let link = d.join("link");
    std::os::unix::fs::symlink(&a, &link).unwrap();
    assert_eq!(output_among_inputs(&link, &inputs), Some(a.as_path()));
    // A new file, and an existing file that is no input.
    assert_eq!(output_among_inputs(&d.join("new"), &inputs), None);
    assert_eq!(output_among_inputs(&b, &[a.as_path()]), None);
    let _ = std::fs::remove_dir_all(&d);
}
