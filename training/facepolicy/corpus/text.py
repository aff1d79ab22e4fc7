"""Sentences to speak. Written for this project (no licence questions): hand-written sentences
per language chosen to cover each language's phonemes, and for English a small grammar that
composes many more from a vocabulary covering every English phoneme."""
from __future__ import annotations

import numpy as np

ENGLISH = [
    "The quick brown fox jumps over the lazy dog.",
    "Bob may pick a cup of tea before the big match.",
    "She measured the beige treasure with great pleasure.",
    "Which church bell rang at the edge of the village?",
    "Thin threads of smoke rose through the thick northern fog.",
    "My mother bought a bag of plums and a jar of jam.",
    "Judge the fudge by its shape, not by its price.",
    "A young boy enjoyed the noisy toy on the boat.",
    "We were wondering where the white whale would swim.",
    "Please put the paper back in the blue box.",
    "Five fine violins filled the vast room with music.",
    "The hungry dog chewed a huge bone in the yard.",
    "Ruth thought that both of them were worth the truth.",
    "Could you look at the book on the wooden shelf?",
    "The cat sat on the mat and watched the rat.",
    "Good morning, how are you feeling today?",
    "I would like a glass of water, please.",
    "Her voice was soft, but the message was clear.",
    "Mop the floor, then open the window to air the room.",
    "Every evening the old man feeds the pigeons bread.",
    "The pilot announced a bumpy flight over the mountains.",
    "Big bubbles burst above the boiling pot.",
    "Peter Piper's people prefer purple peppers.",
    "Sugar and spice make the pudding smell nice.",
    "The azure sky looked unusual after the storm.",
    "Our house is near the river, past the tower.",
    "Thank you for the lovely birthday present.",
    "A thousand voices shouted at the same moment.",
    "Jack quickly fixed the broken zipper on his jacket.",
    "Maybe the baby wants some milk and a nap.",
    "Fresh fish and chips were served on a plate.",
    "The weather changed, so we stayed at home.",
    "Could you tell me the way to the station?",
    "Measure twice and cut once, my father used to say.",
    "The children played happily in the warm sunshine.",
    "Nobody knew the answer to the final question.",
    "Pass me the butter and the marmalade, please.",
    "The orchestra performed a beautiful symphony.",
    "I am not sure whether the shop is open on Sunday.",
    "Her brother moved to a farm in the north.",
    "Bring the umbrella, it might rain this afternoon.",
    "The museum has a famous collection of maps.",
    "Think about the problem before you answer.",
    "The garage door opened with a loud creak.",
    "Apples, pears and plums grow in the garden.",
    "He pointed at the moon and smiled at me.",
    "Oh no, I forgot my keys in the car again.",
    "Let us meet at noon by the old oak tree.",
    "The puppy pulled the blanket off the bed.",
    "Wash your hands before you touch the food.",
    "A map, a lamp and a compass were in the bag.",
    "Vivid visions of the future filled his dreams.",
    "The zoo keeper fed the zebras at ten o'clock.",
    "My favourite month is June, because of the flowers.",
    "She sells sea shells by the sea shore.",
    "Did you hear the thunder in the middle of the night?",
    "We bought bread, butter, beans and bananas.",
    "The lawyer paused and looked at the jury.",
    "Early birds usually find the worms first.",
    "Mm, this soup tastes much better than yesterday.",
]

# A tiny grammar for more English: subject, verb, object, place and time, each list chosen so
# that together they use every English consonant and vowel many times.
_SUBJECTS = ["The man", "My mother", "A young boy", "Her brother", "The pilot", "Our teacher", "The baby",
             "A thirsty horse", "The judge", "Each child", "The shy girl", "A busy waiter", "The old farmer",
             "My neighbour", "The French chef", "A tall soldier", "The nurse", "Your uncle", "The poet",
             "Bob", "Maria", "Uncle Joe", "The twins", "A clever mouse", "The queen"]
_VERBS = ["bought", "measured", "wanted", "pushed", "found", "threw", "watched", "painted", "chose",
          "borrowed", "fixed", "carried", "opened", "dropped", "washed", "loved", "beat", "mixed",
          "thanked", "visited", "moved", "buried", "judged", "joined", "pulled"]
_OBJECTS = ["a big blue box", "the beige vase", "a bag of plums", "the heavy anchor", "a jar of jam",
            "a thousand coins", "the yellow boat", "a warm woolen hat", "the broken watch",
            "a pair of shoes", "the map of the zoo", "a fresh fish", "the usual treasure",
            "a cup of coffee", "the noisy toy", "a pot of soup", "the purple umbrella", "a bunch of grapes",
            "the cheap ring", "a huge pumpkin", "the leather wallet", "some buttered bread", "the azure kite"]
_PLACES = ["at the market", "by the river", "in the garden", "near the church", "under the bridge",
           "on the boat", "behind the house", "at the top of the hill", "in the museum", "beside the pool",
           "at the village fair", "in the kitchen", "on the northern path", "by the garage", "in the park"]
_TIMES = ["this morning", "yesterday", "on Thursday", "every June", "at noon", "last year", "before dinner",
          "after the storm", "at midnight", "twice a month", "in the evening", "on my birthday"]
_FRAMES = ["{S} {V} {O} {P}.", "{S} {V} {O} {T}.", "{T}, {s} {V} {O} {P}.", "Why {do} {s} want {O}?",
           "{S} never {v2} {O}.", "Did {s} really say that {s2} {V} {O}?", "{S} {V} {O}, and then {s2} {V2} it {P}."]
_PRESENT = {"bought": "buys", "measured": "measures", "wanted": "wants", "pushed": "pushes", "found": "finds",
            "threw": "throws", "watched": "watches", "painted": "paints", "chose": "chooses", "borrowed": "borrows",
            "fixed": "fixes", "carried": "carries", "opened": "opens", "dropped": "drops", "washed": "washes",
            "loved": "loves", "beat": "beats", "mixed": "mixes", "thanked": "thanks", "visited": "visits",
            "moved": "moves", "buried": "buries", "judged": "judges", "joined": "joins", "pulled": "pulls"}


def english_sentence(rng: np.random.Generator) -> str:
    pick = lambda xs: xs[int(rng.integers(len(xs)))]  # noqa: E731
    s, s2 = pick(_SUBJECTS), pick(_SUBJECTS)
    v, v2 = pick(_VERBS), pick(_VERBS)
    frame = pick(_FRAMES)
    low = lambda x: x if x[0].isupper() and not x.startswith(("The", "A ", "My", "Her", "Our", "Each", "Your", "Some")) else x[0].lower() + x[1:]  # noqa: E731
    text = frame.format(S=s, s=low(s), s2=low(s2), V=v, V2=v2, v2=_PRESENT[v2], O=pick(_OBJECTS),
                        P=pick(_PLACES), T=pick(_TIMES), do="does")
    return text[0].upper() + text[1:]


OTHER = {
    "de": [
        "Der schnelle braune Fuchs springt über den faulen Hund.",
        "Meine Mutter kauft jeden Morgen frische Brötchen beim Bäcker.",
        "Zwölf Boxkämpfer jagen Viktor quer über den großen Sylter Deich.",
        "Im Sommer schwimmen wir gern im kühlen Bergsee.",
        "Möchtest du noch ein Stück Apfelkuchen mit Sahne?",
        "Die Kinder spielen fröhlich auf der grünen Wiese.",
        "Ich habe das Buch gestern in der Bibliothek gefunden.",
        "Bitte schließen Sie das Fenster, es zieht.",
        "Der Zug nach München fährt um halb acht ab.",
        "Psychologen übten täglich mit ihren Patienten.",
        "Auf dem Markt gibt es Pflaumen, Birnen und Erdbeeren.",
        "Wir treffen uns morgen Abend am Bahnhof.",
        "Das Wetter war kalt, aber die Sonne schien.",
        "Eine Brücke aus Stein führt über den breiten Fluss.",
        "Heute Abend kochen wir Suppe mit Gemüse.",
    ],
    "fr": [
        "Le vif renard brun saute par-dessus le chien paresseux.",
        "Ma mère achète du pain frais tous les matins.",
        "Voulez-vous un peu de fromage avec votre vin?",
        "Les enfants jouent joyeusement dans le jardin public.",
        "Il fait beau aujourd'hui, allons nous promener au bord de la mer.",
        "Un bon bain chaud me fait toujours du bien.",
        "Le train pour Bordeaux part à huit heures précises.",
        "Pierre a perdu son parapluie dans le métro.",
        "Nous avons mangé une soupe à l'oignon délicieuse.",
        "Cette chanson me rappelle mon enfance à la campagne.",
        "Les feuilles tombent doucement en automne.",
        "Ouvrez la fenêtre, s'il vous plaît, il fait chaud.",
        "Le boulanger chantait en préparant les croissants.",
        "Où est la bibliothèque municipale?",
        "Juliette a gagné le premier prix du concours.",
    ],
    "es": [
        "El veloz murciélago hindú comía feliz cardillo y kiwi.",
        "Mi madre compra pan fresco todas las mañanas.",
        "¿Quieres un poco de agua o prefieres un zumo?",
        "Los niños juegan en el parque después de la escuela.",
        "El tren a Barcelona sale a las ocho en punto.",
        "Hace mucho calor, vamos a la playa.",
        "Pablo perdió su paraguas en el autobús.",
        "La guitarra sonaba bajo la luz de la luna.",
        "Mañana visitaremos a nuestros abuelos en el pueblo.",
        "El perro ladra cuando llega el cartero.",
        "Me gusta mucho la música de la orquesta.",
        "Abre la ventana, por favor, hace calor.",
        "Los pájaros cantan al amanecer en el bosque.",
        "¿Dónde está la biblioteca municipal?",
        "Juan y Beatriz bailaron toda la noche.",
        "Tengo un gato grande y un gorro gris.",
    ],
    "it": [
        "Ma la volpe, col suo balzo, ha raggiunto il quieto Fido.",
        "Mia madre compra il pane fresco ogni mattina.",
        "Vuoi un bicchiere d'acqua o un caffè?",
        "I bambini giocano felici nel giardino.",
        "Il treno per Milano parte alle otto in punto.",
        "Oggi fa bel tempo, andiamo al mare.",
        "Paolo ha perso l'ombrello sull'autobus.",
        "La pizza margherita è buonissima.",
        "Domani visiteremo i nonni in campagna.",
        "Il gatto dorme sul divano tutto il giorno.",
        "Mi piace molto la musica classica.",
        "Apri la finestra, per favore, fa caldo.",
        "Gli uccelli cantano all'alba nel bosco.",
        "Dov'è la biblioteca comunale?",
        "Giovanni e Beatrice hanno ballato tutta la notte.",
        "Il pesce nuota nella piscina e la zanzara vola sullo zero.",
    ],
    "pt-BR": [
        "A rápida raposa marrom pula sobre o cão preguiçoso.",
        "Minha mãe compra pão fresco todas as manhãs.",
        "Você quer um copo de água ou um suco?",
        "As crianças brincam felizes no jardim.",
        "O trem para São Paulo sai às oito em ponto.",
        "Hoje está um dia lindo, vamos à praia.",
        "Paulo perdeu o guarda-chuva no ônibus.",
        "O violão tocava baixinho sob a lua cheia.",
        "Amanhã vamos visitar os avós no interior.",
        "O cachorro late quando o carteiro chega.",
        "Eu gosto muito de música brasileira.",
        "Abra a janela, por favor, está calor.",
        "Os pássaros cantam de manhã na floresta.",
        "Onde fica a biblioteca da cidade?",
        "João e Beatriz dançaram a noite inteira.",
        "Meu filho trabalha com a mulher.",
        "Tempo bom, sim, um mundo lindo.",
    ],
    "nl": [
        "De snelle bruine vos springt over de luie hond.",
        "Mijn moeder koopt elke ochtend vers brood bij de bakker.",
        "Wil je een glas water of liever thee?",
        "De kinderen spelen vrolijk in de tuin.",
        "De trein naar Amsterdam vertrekt om acht uur.",
        "Vandaag is het mooi weer, laten we naar het strand gaan.",
        "Pieter heeft zijn paraplu in de bus laten liggen.",
        "We fietsen langs de grachten en de molens.",
        "Morgen bezoeken we onze grootouders.",
        "De hond blaft als de postbode komt.",
        "Ik hou van muziek en van boeken lezen.",
        "Doe het raam open, alsjeblieft, het is warm.",
        "De vogels zingen vroeg in het bos.",
        "Waar is de openbare bibliotheek?",
        "Jan en Marieke hebben de hele nacht gedanst.",
        "De deur van de bus staat open.",
        "De hut staat aan de rand van de duinen.",
    ],
    "pl": [
        "Pchnąć w tę łódź jeża lub ośm skrzyń fig.",
        "Moja mama kupuje świeży chleb każdego ranka.",
        "Czy chcesz szklankę wody albo herbatę?",
        "Dzieci bawią się wesoło w ogrodzie.",
        "Pociąg do Krakowa odjeżdża o ósmej.",
        "Dzisiaj jest piękna pogoda, chodźmy nad morze.",
        "Paweł zgubił parasol w autobusie.",
        "Jutro odwiedzimy dziadków na wsi.",
        "Pies szczeka, kiedy przychodzi listonosz.",
        "Bardzo lubię muzykę i czytanie książek.",
        "Otwórz okno, proszę, jest gorąco.",
        "Ptaki śpiewają wcześnie rano w lesie.",
        "Gdzie jest biblioteka miejska?",
        "Szczęśliwy żółw chrząszcz brzmi w trzcinie.",
        "Basia i Marek tańczyli całą noc.",
        "Idę do rzeki z dzwonem i dżemem.",
        "Źle, cisza, szum i żaba.",
    ],
    "ru": [
        "Съешь же ещё этих мягких французских булок да выпей чаю.",
        "Моя мама каждое утро покупает свежий хлеб.",
        "Хочешь стакан воды или чашку чая?",
        "Дети весело играют во дворе.",
        "Поезд в Москву отправляется в восемь часов.",
        "Сегодня хорошая погода, пойдём гулять в парк.",
        "Павел забыл свой зонт в автобусе.",
        "Завтра мы поедем к бабушке в деревню.",
        "Собака лает, когда приходит почтальон.",
        "Я очень люблю музыку и книги.",
        "Открой окно, пожалуйста, здесь жарко.",
        "Птицы поют рано утром в лесу.",
        "Где находится городская библиотека?",
        "Щука плавает в широкой реке.",
        "Борис и Вера танцевали всю ночь.",
        "Лук, мышь, рыба, жук и щи на столе.",
    ],
}


def aligner_vocabulary() -> set[str]:
    """Words pocketsphinx's English dictionary knows (texts for aligned voices must use only these)."""
    from importlib import resources

    path = resources.files("pocketsphinx") / "model" / "en-us" / "cmudict-en-us.dict"
    return {line.split(maxsplit=1)[0].split("(")[0] for line in path.read_text().splitlines() if line.strip()}


def utterance_texts(language: str, count: int, rng: np.random.Generator, vocabulary: set[str] | None = None,
                    max_sentences: int = 2) -> list[str]:
    """`count` texts of one or two sentences; English mixes hand-written and composed sentences.
    With a vocabulary, sentences using other words are drawn again."""
    from ..speech.align import words_for_alignment

    out = []
    while len(out) < count:
        text = _one_text(language, rng, max_sentences)
        if vocabulary is None or all(w in vocabulary for w in words_for_alignment(text)):
            out.append(text)
    return out


def _one_text(language: str, rng: np.random.Generator, max_sentences: int = 2) -> str:
    parts = []
    for _ in range(1 if rng.random() < 0.6 or max_sentences == 1 else 2):
        if language.startswith("en"):
            parts.append(ENGLISH[int(rng.integers(len(ENGLISH)))] if rng.random() < 0.4 else english_sentence(rng))
        else:
            pool = OTHER[language]
            parts.append(pool[int(rng.integers(len(pool)))])
    return " ".join(parts)
