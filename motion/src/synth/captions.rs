//! InterHuman-style captions: several paraphrases per class, three lines per clip.
//!
//! Templates name the actor `{A}` and the reactor `{B}`. Each line picks one of two reference
//! styles: neutral ("one person" / "the other person", only where a single `{A}` comes first) or by file
//! order ("the first person" / "the second person"), which follows the persons' order in the
//! files, so swapping roles swaps the wording. `{hand}` / `{bhand}` are the actor's / reactor's
//! hand ("left", "right"), `{hands}` is "the left hand", "the right hand" or "both hands",
//! `{side}` a direction in the actor's own frame. Sides are the persons' own, so mirroring a
//! clip and its captions (`crate::text::mirror_caption`) stays consistent.

use crate::rng::Rng;

use super::{Hand, InteractionClass};

/// Caption templates per class (at least five each).
pub(crate) fn templates(class: InteractionClass) -> &'static [&'static str] {
    use InteractionClass as C;
    match class {
        C::Handshake => &[
            "Two people shake hands.",
            "{A} extends the {hand} hand and {B} shakes it.",
            "{A} offers a {hand} hand for a handshake, and {B} takes it.",
            "Two people greet each other with a {hand}-handed handshake.",
            "{A} reaches out with the {hand} hand; {B} grasps it and they shake hands.",
            "Two people stand facing each other and shake {hand} hands.",
            "{B} shakes the {hand} hand that {A} holds out.",
        ],
        C::HighFive => &[
            "Two people give each other a high five.",
            "{A} raises the {hand} hand and {B} high-fives it with the {bhand} hand.",
            "{A} holds up a {hand} hand for a high five and {B} slaps it.",
            "Two people slap their raised hands together in a high five.",
            "{A} lifts the {hand} hand, and {B} answers with a high five.",
            "{B} meets the raised {hand} hand of {A} with a high five.",
        ],
        C::WaveBack => &[
            "{A} waves with the {hand} hand and {B} waves back.",
            "{A} waves the {hand} hand in greeting; {B} waves back with the {bhand} hand.",
            "Two people wave at each other.",
            "{A} greets {B} with a {hand}-handed wave, and {B} returns the wave.",
            "{B} waves back after {A} raises the {hand} hand and waves.",
            "Seeing {A} wave, {B} lifts the {bhand} hand and waves back.",
        ],
        C::BowBack => &[
            "Two people bow to each other.",
            "{A} bows and {B} bows back.",
            "{A} bends forward in a bow, and {B} returns the bow.",
            "{A} bows politely; {B} responds with a bow.",
            "{A} bows to {B}, who bows in return.",
            "Two people greet each other with a bow, one after the other.",
        ],
        C::Hug => &[
            "Two people embrace each other.",
            "{A} opens both arms and steps forward; {B} hugs back.",
            "Two people hug.",
            "{A} steps in for a hug and {B} embraces back.",
            "{A} reaches out for a hug and {B} returns it.",
            "Two people hug each other warmly, then let go.",
        ],
        C::PushStumble => &[
            "{A} pushes {B} with {hands}, and {B} stumbles backward.",
            "{A} shoves {B}, who staggers back.",
            "{A} pushes {B} away, and {B} steps back to keep balance.",
            "{A} pushes {B} in the chest with {hands}; {B} stumbles back.",
            "{B} is pushed by {A} and stumbles a few steps backward.",
            "{A} shoves {B} with {hands}.",
        ],
        C::PunchDodge => &[
            "{A} throws a punch with the {hand} fist and {B} dodges it.",
            "{A} punches at {B}, who leans away to avoid the blow.",
            "{A} swings a {hand} punch at the head of {B}; {B} ducks out of the way.",
            "Two people spar; {A} punches with the {hand} hand and {B} evades.",
            "{B} dodges a {hand}-handed punch from {A}.",
            "{A} jabs with the {hand} hand, and {B} slips the punch by leaning aside.",
        ],
        C::HandOver => &[
            "{A} hands an object to {B}.",
            "{A} holds out something in the {hand} hand and {B} takes it.",
            "{A} passes an object with the {hand} hand, and {B} reaches out to receive it.",
            "{B} takes the item that {A} offers with the {hand} hand.",
            "Two people pass an object from one to the other.",
            "{A} gives {B} something, and {B} takes it with the {bhand} hand.",
        ],
        C::PointLook => &[
            "{A} points to the {side} with the {hand} hand, and {B} turns to look.",
            "{A} points at something on the {side}; {B} turns the head to look there.",
            "{A} raises the {hand} arm and points, and {B} looks where it points.",
            "{B} follows the pointing {hand} hand of {A} and looks that way.",
            "{A} shows {B} something by pointing to the {side}.",
            "{A} points into the distance with the {hand} hand and {B} turns to see.",
        ],
        C::FollowStep => &[
            "{A} steps to the {side} and {B} follows the step.",
            "{A} takes a step to the {side}, and {B} mirrors it.",
            "Two people face each other; {A} sidesteps to the {side} and {B} copies the move.",
            "{B} mirrors the side step of {A}.",
            "{A} moves sideways to the {side}; {B} follows to stay opposite.",
            "{A} shifts a step to the {side} and {B} steps along.",
        ],
        C::ClapTogether => &[
            "Two people clap their hands together.",
            "{A} raises both hands and {B} claps them.",
            "Two people play a clapping game, pressing their palms together.",
            "{A} holds up both palms and {B} claps against them.",
            "Two people face each other and clap both hands against each other's hands.",
            "{A} lifts both hands, and {B} meets them with a clap.",
        ],
        C::ApproachStop => &[
            "{A} walks up to {B} and stops at a polite distance.",
            "{A} approaches {B} and stops a comfortable distance away.",
            "{A} walks toward {B}, who looks up; {A} stops in front of {B}.",
            "{B} notices {A} approaching and turns to face them.",
            "{A} approaches {B} and halts politely in front of them.",
            "{A} comes closer and stops at arm's length from {B}.",
        ],
    }
}

/// What the placeholders of a clip's captions stand for.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CaptionFacts {
    pub class: InteractionClass,
    /// Index (0 or 1) of the actor in the files.
    pub actor: usize,
    pub hand: Hand,
    pub reactor_hand: Hand,
    /// A direction in the actor's frame, for point and step classes.
    pub side: Hand,
}

/// Three distinct caption lines for a clip.
pub(crate) fn captions(facts: &CaptionFacts, rng: &mut Rng, lines: usize) -> Vec<String> {
    let t = templates(facts.class);
    let mut order: Vec<usize> = (0..t.len()).collect();
    // Partial Fisher-Yates: the first `lines` entries are a uniform random choice.
    for i in 0..lines.min(order.len()) {
        let j = i + rng.below(order.len() - i);
        order.swap(i, j);
    }
    order
        .into_iter()
        .take(lines)
        .map(|i| render(t[i], facts, rng.bool(0.5)))
        .collect()
}

/// Fill a template; `neutral` asks for "one person" / "the other person" where it reads well.
pub(crate) fn render(template: &str, facts: &CaptionFacts, neutral: bool) -> String {
    let a_pos = template.find("{A}");
    let b_pos = template.find("{B}");
    // "One person" reads well only as the first mention and only once.
    let neutral_ok = template.matches("{A}").count() == 1
        && match (a_pos, b_pos) {
            (Some(a), Some(b)) => a < b,
            (Some(_), None) => true,
            _ => false,
        };
    let (a, b) = if neutral && neutral_ok {
        ("one person", "the other person")
    } else if facts.actor == 0 {
        ("the first person", "the second person")
    } else {
        ("the second person", "the first person")
    };
    let hands = match facts.hand {
        Hand::Both => "both hands",
        Hand::Left => "the left hand",
        _ => "the right hand",
    };
    let s = template
        .replace("{A}", a)
        .replace("{B}", b)
        .replace("{hands}", hands)
        .replace("{hand}", facts.hand.word())
        .replace("{bhand}", facts.reactor_hand.word())
        .replace("{side}", facts.side.word());
    capitalise(&s)
}

fn capitalise(s: &str) -> String {
    let mut cs = s.chars();
    match cs.next() {
        Some(c) => c.to_uppercase().collect::<String>() + cs.as_str(),
        None => String::new(),
    }
}
