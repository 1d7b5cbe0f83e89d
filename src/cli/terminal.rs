//! Text for a terminal: names from input files (a glTF node, a USD prim, a path) can hold control
//! characters (ESC starts a terminal escape sequence, CR rewrites the line, a newline forges one of
//! our own lines), so every line the command line prints shows them escaped instead.

use std::borrow::Cow;
use std::fmt::Display;

/// `text` with each control character written as `\u{..}`; unchanged (borrowed) when it has none.
pub fn shown(text: &str) -> Cow<'_, str> {
    if !text.chars().any(char::is_control) {
        return Cow::Borrowed(text);
    }
    Cow::Owned(text.chars().map(|c| if c.is_control() { format!("\\u{{{:x}}}", c as u32) } else { c.to_string() }).collect())
}

/// `println!` with control characters escaped.
macro_rules! println_shown {
    ($($arg:tt)*) => { println!("{}", $crate::cli::terminal::shown(&format!($($arg)*))) };
}
pub(crate) use println_shown;

/// `skelcache: warning: ...` on stderr.
pub fn warning(text: impl Display) {
    eprintln!("skelcache: warning: {}", shown(&text.to_string()));
}

/// `skelcache: error: ...` on stderr.
pub fn error(text: impl Display) {
    eprintln!("skelcache: error: {}", shown(&text.to_string()));
}

#[cfg(test)]
mod tests {
    use super::shown;

    #[test]
    fn control_characters_are_escaped_and_other_text_is_kept() {
        assert_eq!(shown("left\u{1b}[2J\rleg\nwarning: ok\u{7}"), "left\\u{1b}[2J\\u{d}leg\\u{a}warning: ok\\u{7}");
        assert_eq!(shown("épaule 🦴 (2 of 3)"), "épaule 🦴 (2 of 3)");
        assert!(matches!(shown("plain"), std::borrow::Cow::Borrowed(_)));
    }
}
