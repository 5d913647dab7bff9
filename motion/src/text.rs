//! Caption text helpers: left/right mirroring of captions to match a mirrored motion.

/// Mirror a caption: swap left/right words and clockwise/counterclockwise.
///
/// Works on whole words, so "counterclockwise" becomes "clockwise" (not the
/// "countercounterclockwise" of substring replacement in the public code), keeps the case of
/// each word, and handles hyphenated and "anti" spellings.
pub fn mirror_caption(text: &str) -> String {
    let chars: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len() + 8);
    let mut i = 0;
    while i < chars.len() {
        if !chars[i].is_alphabetic() {
            out.push(chars[i]);
            i += 1;
            continue;
        }
        let start = i;
        while i < chars.len() && chars[i].is_alphabetic() {
            i += 1;
        }
        let word: String = chars[start..i].iter().collect();
        let lower = word.to_lowercase();
        // "counter-clockwise" / "anti-clockwise" as one word.
        if (lower == "counter" || lower == "anti") && chars.get(i) == Some(&'-') {
            let rest_start = i + 1;
            let mut k = rest_start;
            while k < chars.len() && chars[k].is_alphabetic() {
                k += 1;
            }
            let next: String = chars[rest_start..k].iter().collect();
            if next.to_lowercase() == "clockwise" {
                out.push_str(&match_case(&word, "clockwise"));
                i = k;
                continue;
            }
        }
        let swapped = match lower.as_str() {
            "left" => Some("right"),
            "right" => Some("left"),
            "leftward" => Some("rightward"),
            "rightward" => Some("leftward"),
            "leftwards" => Some("rightwards"),
            "rightwards" => Some("leftwards"),
            "lefthand" => Some("righthand"),
            "righthand" => Some("lefthand"),
            "clockwise" => Some("counterclockwise"),
            "counterclockwise" | "anticlockwise" => Some("clockwise"),
            _ => None,
        };
        match swapped {
            Some(s) => out.push_str(&match_case(&word, s)),
            None => out.push_str(&word),
        }
    }
    out
}

/// `replacement` written in the case pattern of `original` (lower, Capitalised or UPPER).
fn match_case(original: &str, replacement: &str) -> String {
    let letters: Vec<char> = original.chars().collect();
    if letters.len() > 1 && letters.iter().all(|c| c.is_uppercase()) {
        return replacement.to_uppercase();
    }
    if letters.first().is_some_and(|c| c.is_uppercase()) {
        let mut cs = replacement.chars();
        return cs
            .next()
            .map(|c| c.to_uppercase().collect::<String>() + cs.as_str())
            .unwrap_or_default();
    }
    replacement.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn swaps_sides_and_turning_direction_by_whole_words() {
        assert_eq!(
            mirror_caption("One person raises the left hand; the other turns counterclockwise."),
            "One person raises the right hand; the other turns clockwise."
        );
        assert_eq!(
            mirror_caption("Turn clockwise, then Right."),
            "Turn counterclockwise, then Left."
        );
        assert_eq!(mirror_caption("LEFT and right"), "RIGHT and left");
        assert_eq!(mirror_caption("spins counter-clockwise"), "spins clockwise");
        assert_eq!(mirror_caption("spins Anti-clockwise"), "spins Clockwise");
        assert_eq!(mirror_caption("anticlockwise"), "clockwise");
        assert_eq!(mirror_caption("steps leftwards"), "steps rightwards");
        // Words that merely contain the letters stay.
        assert_eq!(
            mirror_caption("bright copyright leftover"),
            "bright copyright leftover"
        );
    }

    #[test]
    fn mirroring_twice_restores_the_caption() {
        for s in [
            "the left person waves clockwise",
            "Right hand, counterclockwise!",
            "no sides here",
        ] {
            assert_eq!(mirror_caption(&mirror_caption(s)), s);
        }
    }
}
