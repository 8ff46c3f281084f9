# One claw: what it holds and how far it is open.

uint8 FREE=0          # not holding anything (open, or closed on nothing)
uint8 GRIPPING=1      # closed on the bark and holding
uint8 SLIPPED=2       # was gripping and lost the grip
uint8 UNKNOWN=255     # not measured

string name           # claw1 .. claw4 (the claw channel of the leg)
uint8 grip            # FREE, GRIPPING, SLIPPED or UNKNOWN
float64 angle         # claw opening [rad]; 0 closed; NaN when unknown
bool closed           # the claw is closed far enough for the leg to support the body
