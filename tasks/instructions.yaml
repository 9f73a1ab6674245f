# Instruction templates per task, split by language generalisation.
# `seen` templates are the only ones used for training data; `unseen_language` holds
# synonyms and rephrasings used only in evaluation. Placeholders: {object} (e.g. "red
# ball"), {letter}, {gate}, {tray}; every template may get a gait phrase appended.
gait_phrases:
  seen: ["", " with a trotting gait", " while trotting"]
  unseen_language: ["", " using a trot", " in a trot"]
tasks:
  go_to:
    seen:
      - "go to the {object}"
      - "walk to the {object}"
      - "move to the {object}"
      - "go towards the {object}"
      - "approach the {object}"
    unseen_language:
      - "navigate to the {object}"
      - "head over to the {object}"
      - "make your way to the {object}"
      - "find the {object} and go there"
      - "get close to the {object}"
  distinguish:
    seen:
      - "distinguish letter {letter}"
      - "go to the letter {letter}"
      - "face the letter {letter}"
      - "find the letter {letter}"
    unseen_language:
      - "identify the letter {letter}"
      - "pick out the board showing {letter}"
      - "which board has the letter {letter}? go to it"
      - "turn towards the sign with {letter} on it"
  go_avoid:
    seen:
      - "go to the {object} and avoid the obstacle"
      - "walk to the {object} without hitting the obstacle"
      - "go to the {object}, avoid obstacles"
      - "reach the {object} and stay clear of the obstacle"
    unseen_language:
      - "navigate to the {object} while dodging the obstacle"
      - "head to the {object} but steer clear of anything in the way"
      - "get to the {object} without bumping into the obstacle"
      - "make your way to the {object}, evading obstacles"
  go_through:
    seen:
      - "go through the {gate}"
      - "walk through the {gate}"
      - "pass through the {gate}"
      - "go across the {gate}"
    unseen_language:
      - "traverse the {gate}"
      - "make your way through the {gate}"
      - "cross through the {gate} without touching it"
      - "navigate through the {gate}"
  crawl:
    seen:
      - "crawl through the bar"
      - "crawl under the bar"
      - "go under the bar"
      - "crawl beneath the bar and keep going"
    unseen_language:
      - "duck under the barrier"
      - "stay low and pass below the pole"
      - "squeeze under the crossbar"
      - "lower your body and get past the bar"
  unload:
    seen:
      - "unload the ball into the {tray}"
      - "put the ball in the {tray}"
      - "drop the ball into the {tray}"
      - "deliver the ball to the {tray}"
    unseen_language:
      - "tip the ball into the {tray}"
      - "dump your ball in the {tray}"
      - "release the ball you carry into the {tray}"
      - "empty the ball into the {tray}"
