/** Side-effect entry: importing it registers `<face-policy>`. */
import { defineFacePolicyElement } from './embed/element';

defineFacePolicyElement();
